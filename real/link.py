"""The cflib links of a fleet: connecting, timeouts, disconnecting.

```python
link = FleetLink(["radio://0/80/2M/E7E7E7E701", "sim://1"], RadioSettings(), on_event)
link.connect()            # all in parallel; ConnectError / ConnectInterrupted, links closed
cf = link.cf(0)           # the cflib Crazyflie of drone 0
link.close()              # close every link (idempotent)
```

``connect`` opens every link at once (one thread per URI, each cflib ``SyncCrazyflie``
with the TOC cache of ``radio.cache_dir``) and waits at most ``radio.connect_timeout``
s (cflib's ``open_link`` can wait forever), then waits for the parameters. Any failure
closes every link and raises :class:`ConnectError` with one line naming the URIs that
did not connect and why (``could not connect to udp://10.0.0.5:2000: no answer within
10 s``). Ctrl-C while connecting closes the links and raises :class:`ConnectInterrupted`
(a ``RuntimeError``, so the CLI prints one line). cflib's own warnings (link errors, which
cflib logs with a traceback) become events (``kind`` ``"link"``, first line) instead of
reaching stderr.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable

from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from real.fleet_config import RadioSettings

EventSink = Callable[[int | None, str, str], None]
"""``(drone index or None, kind, text)``: where the link reports what happens."""


class ConnectError(RuntimeError):
    """Some drones of the fleet did not connect (the message names them)."""


class ConnectInterrupted(RuntimeError):
    """Ctrl-C while connecting: every link was closed, nothing flew."""


def call_with_timeout(fn, timeout: float, what: str):
    """Run ``fn()`` in a daemon thread; its result, or TimeoutError naming ``what`` after
    ``timeout`` s."""
    box: dict = {}

    def run() -> None:
        try:
            box["value"] = fn()
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller
            box["error"] = e

    th = threading.Thread(target=run, name=f"cflib:{what}", daemon=True)
    th.start()
    th.join(timeout)
    if th.is_alive():
        raise TimeoutError(f"{what}: no answer within {timeout} s")
    if "error" in box:
        raise box["error"]
    return box.get("value")


def _reason(err: BaseException) -> str:
    """One line out of a cflib connection error (its messages carry a traceback)."""
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    for ln in lines:
        if ln.startswith("Exception:"):
            return ln[len("Exception:") :].strip() or lines[0]
    return lines[0] if lines else type(err).__name__


class _CflibLogRelay(logging.Handler):
    """cflib's warnings and errors -> the events of the latest fleet link (first line only).

    Installed once on the ``cflib`` logger (so Python's last-resort handler no longer
    prints them with their tracebacks) and kept: cflib's threads may still log after a
    link is closed."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.sink: EventSink | None = None

    def emit(self, record: logging.LogRecord) -> None:
        """logging.Handler emit: pass the message's first line to the sink, as a link event."""
        try:
            msg = record.getMessage()
            if self.sink is not None:
                self.sink(None, "link", f"cflib: {msg.splitlines()[0] if msg else ''}")
        except Exception:  # noqa: BLE001 - a log handler must never raise
            pass


_RELAY = _CflibLogRelay()


class FleetLink:
    """The cflib links of ``uris`` (module docstring); drone i is ``uris[i]``."""

    def __init__(self, uris: list[str], radio: RadioSettings, on_event: EventSink) -> None:
        self.uris = list(uris)
        self.radio = radio
        self.on_event = on_event
        self._scfs: dict[str, SyncCrazyflie] = {}
        self.connected = False

    def cf(self, i: int) -> Crazyflie:
        """The cflib ``Crazyflie`` of drone ``i`` (KeyError-free: RuntimeError when not
        connected)."""
        if not self.connected:
            raise RuntimeError(f"{self.uris[i]}: not connected")
        return self._scfs[self.uris[i]].cf

    def connect(self) -> None:
        """Open every link and wait for the parameters (module docstring)."""
        import cflib.crtp

        import real.simlink

        cflib.crtp.init_drivers()
        real.simlink.register()
        self._install_relay()
        cache = os.path.expanduser(self.radio.cache_dir)
        os.makedirs(cache, exist_ok=True)
        self._scfs = {u: SyncCrazyflie(u, cf=Crazyflie(rw_cache=cache)) for u in self.uris}
        timeout = self.radio.connect_timeout
        errors: dict[str, str] = {}
        try:
            self._open_all(timeout, errors)
            if not errors:
                self.connected = True
                for u in self.uris:
                    try:
                        call_with_timeout(self._scfs[u].wait_for_params, timeout,
                                          "parameters")  # fmt: skip
                    except TimeoutError as e:
                        errors[u] = str(e)
        except KeyboardInterrupt:
            self.close()
            raise ConnectInterrupted(
                f"interrupted (Ctrl-C) while connecting to {', '.join(self.uris)}: every link "
                "closed, nothing flew"
            ) from None
        if errors:
            self.close()
            first, *rest = errors.items()
            more = f" (and {len(rest)} more: {', '.join(u for u, _ in rest)})" if rest else ""
            raise ConnectError(f"could not connect to {first[0]}: {first[1]}{more}")
        self.on_event(None, "connect", f"connected to {self.uris}")

    def _open_all(self, timeout: float, errors: dict[str, str]) -> None:
        """``open_link`` of every URI in parallel, at most ``timeout`` s in all; failures and
        the URIs still opening go into ``errors``."""
        done: dict[str, BaseException | None] = {}

        def open_one(uri: str) -> None:
            try:
                self._scfs[uri].open_link()
                done[uri] = None
            except BaseException as e:  # noqa: BLE001 - reported by the caller
                done[uri] = e

        threads = [threading.Thread(target=open_one, args=(u,), name=f"connect {u}", daemon=True)
                   for u in self.uris]  # fmt: skip
        for th in threads:
            th.start()
        deadline = time.monotonic() + timeout
        for th in threads:
            th.join(max(deadline - time.monotonic(), 0.0))
        for u in self.uris:
            if u not in done:
                errors[u] = f"no answer within {timeout} s"
            elif done[u] is not None:
                errors[u] = _reason(done[u])  # type: ignore[arg-type]

    def _install_relay(self) -> None:
        log = logging.getLogger("cflib")
        if _RELAY not in log.handlers:
            log.addHandler(_RELAY)
        _RELAY.sink = self.on_event

    def close(self) -> None:
        """Close every link, opened or still opening, each within ``radio.command_timeout``
        s (idempotent)."""
        scfs, self._scfs = self._scfs, {}
        was_connected, self.connected = self.connected, False

        def close_one(uri: str, scf: SyncCrazyflie) -> None:
            try:
                if scf.is_link_open():
                    call_with_timeout(scf.close_link, self.radio.command_timeout,
                                      f"{uri}: close")  # fmt: skip
                else:  # still opening (or failed): stop cflib's link threads
                    call_with_timeout(scf.cf.close_link, self.radio.command_timeout,
                                      f"{uri}: close")  # fmt: skip
            except Exception as e:  # noqa: BLE001 - closing must go on
                self.on_event(None, "link", f"{uri}: close failed: {_reason(e)}")

        threads = [threading.Thread(target=close_one, args=kv, daemon=True) for kv in scfs.items()]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        if was_connected:
            self.on_event(None, "connect", "disconnected")
