"""Clocks: where the time of a flight comes from.

A real flight runs on the wall clock (:class:`WallClock`). A flight against a simulated
world can run on the world's own time instead (``SimWorld(WorldConfig(realtime=False))``
and its ``clock``): ``sleep(s)`` then steps the simulation by ``s`` seconds at once, so a
20 s flight takes as long as computing it, and the same inputs give the same samples.

```python
clock = WallClock()            # or real.simlink.world().clock on simulated time
t0 = clock.now(); clock.sleep(0.01)
```
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """A source of time (s) that can be waited on."""

    def now(self) -> float:
        """The current time (s, arbitrary origin, never decreasing)."""
        ...

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` s pass (at least a little when ``seconds`` > 0)."""
        ...


class WallClock:
    """The wall clock: ``time.monotonic`` and ``time.sleep``."""

    def now(self) -> float:
        """``time.monotonic()`` (s)."""
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        """``time.sleep(seconds)`` (nothing for ``seconds`` <= 0)."""
        if seconds > 0.0:
            time.sleep(seconds)
