"""Today's optimal CCBS outputs, pinned bit for bit (costs, node counts, plans) so that the
package can be re-arranged without changing a single result."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

import planners
from planners import CCBSConfig, Grid, Roadmap, Shape


def _instances():
    """(name, world, starts, goals, keyword arguments) of the pinned searches."""

    rng = np.random.default_rng(7)
    occ = np.zeros((8, 8), dtype=bool)
    occ[2, 2:6] = True
    occ[5, 1:3] = True
    occ[4:7, 5] = True
    cells = [c for c in zip(*np.nonzero(~occ))]
    order = rng.permutation(len(cells))
    starts = [tuple(int(v) for v in cells[i]) for i in order[:7]]
    goals = [tuple(int(v) for v in cells[i]) for i in order[7:14]]
    g = Grid(occ)
    yield "grid8-k2", g, starts, goals, dict()
    yield (
        "grid8-k3-delta",
        g,
        starts,
        goals,
        dict(connectedness=3, config=CCBSConfig(branching="delta")),
    )
    yield (
        "grid8-k2-reference-vanilla",
        g,
        starts[:5],
        goals[:5],
        dict(
            config=CCBSConfig(
                branching="reference", use_cardinal=False, use_disjoint_splitting=False, hlh_type=0
            )
        ),
    )
    yield "grid8-k4-lp", g, starts, goals, dict(connectedness=4, config=CCBSConfig(hlh_type=1))
    occ3 = np.zeros((5, 5, 3), dtype=bool)
    occ3[2, 1:4, 0:2] = True
    g3 = Grid(occ3, cell_size=0.5)
    s3 = [(0, 0, 0), (4, 4, 0), (0, 4, 1), (4, 0, 2), (2, 0, 2)]
    t3 = [(4, 4, 0), (0, 0, 0), (4, 0, 1), (0, 4, 2), (2, 4, 0)]
    yield "cyl3d-k2", g3, s3, t3, dict(shapes=Shape(0.2, 0.6))
    yield (
        "cyl3d-k3-nodisjoint",
        g3,
        s3,
        t3,
        dict(
            connectedness=3, shapes=Shape(0.2, 0.6), config=CCBSConfig(use_disjoint_splitting=False)
        ),
    )
    rm = Roadmap(
        np.array([[0, 1], [1, 1], [2, 1], [3, 1], [0.5, 0], [2, 0], [3, 0]], float),
        np.array(
            [
                [0, 1],
                [1, 0],
                [1, 2],
                [2, 1],
                [2, 3],
                [2, 5],
                [3, 2],
                [4, 5],
                [5, 4],
                [5, 2],
                [5, 6],
                [6, 5],
            ]
        ),
    )
    yield "counterexample", rm, [4, 5, 1, 0], [6, 5, 3, 1], dict(shapes=Shape(0.3535534))
    yield (
        "counterexample-delta",
        rm,
        [4, 5, 1, 0],
        [6, 5, 3, 1],
        dict(
            shapes=Shape(0.3535534),
            config=CCBSConfig(branching="delta", use_disjoint_splitting=False, hlh_type=0),
        ),
    )


#: status, sum of costs (float.hex), search counters and a hash of the plan's waypoints
PINNED = {
    "grid8-k2": {
        "status": "solved",
        "soc": "0x1.8800000000000p+5",
        "hl_expanded": 2,
        "hl_generated": 5,
        "ll_searches": 11,
        "ll_expanded": 99,
        "plan_sha256": "e9a382311a996c2a9ea98d61ef5969ee96270c3fea7e7b79b6be4b31c944b38a",
    },
    "grid8-k3-delta": {
        "status": "solved",
        "soc": "0x1.7360b57684f12p+5",
        "hl_expanded": 28,
        "hl_generated": 55,
        "ll_searches": 105,
        "ll_expanded": 938,
        "plan_sha256": "460f1c75167ee7d730ded829d8fe2453404b6f8d862de80f23f57948464e3363",
    },
    "grid8-k2-reference-vanilla": {
        "status": "solved",
        "soc": "0x1.0800000000000p+5",
        "hl_expanded": 2,
        "hl_generated": 5,
        "ll_searches": 9,
        "ll_expanded": 79,
        "plan_sha256": "ef1f275c36a76051d82c1d469dd4f59c353f790ba3eabb423c2baa7fad037dbe",
    },
    "grid8-k4-lp": {
        "status": "solved",
        "soc": "0x1.6dca824cf5110p+5",
        "hl_expanded": 49,
        "hl_generated": 92,
        "ll_searches": 176,
        "ll_expanded": 1635,
        "plan_sha256": "e6e1280e34fb4e9f3089ef348e22c5f02a591b466464c0ab9a238fc43eb57b07",
    },
    "cyl3d-k2": {
        "status": "solved",
        "soc": "0x1.4000000000000p+4",
        "hl_expanded": 3,
        "hl_generated": 7,
        "ll_searches": 13,
        "ll_expanded": 156,
        "plan_sha256": "6c83a9f53a4865829daad365511a13ef6424ca4248ad6213fe08f258619fa205",
    },
    "cyl3d-k3-nodisjoint": {
        "status": "solved",
        "soc": "0x1.23e1db337db36p+4",
        "hl_expanded": 4,
        "hl_generated": 9,
        "ll_searches": 21,
        "ll_expanded": 249,
        "plan_sha256": "d76f5710cb5ec9abf1199cd850c42c56071f6ef24e2014e434bbd788854daa00",
    },
    "counterexample": {
        "status": "solved",
        "soc": "0x1.200000439fd42p+3",
        "hl_expanded": 11,
        "hl_generated": 22,
        "ll_searches": 44,
        "ll_expanded": 134,
        "plan_sha256": "e2d462088661931bf0deb8620ec1602be375c06c2d068e52397ab5daeecfdeb7",
    },
    "counterexample-delta": {
        "status": "solved",
        "soc": "0x1.200000439fd42p+3",
        "hl_expanded": 21,
        "hl_generated": 41,
        "ll_searches": 58,
        "ll_expanded": 196,
        "plan_sha256": "e2d462088661931bf0deb8620ec1602be375c06c2d068e52397ab5daeecfdeb7",
    },
}


@pytest.mark.parametrize("case", list(_instances()), ids=lambda c: c[0])
def test_outputs_are_pinned(case):
    name, world, starts, goals, kw = case
    res = planners.solve(world, starts, goals, **kw)
    h = hashlib.sha256()
    for w in res.plan.waypoints:
        h.update(np.ascontiguousarray(w, dtype=float).tobytes())
    got = dict(
        status=res.status,
        soc=res.sum_of_costs.hex(),
        hl_expanded=res.stats.hl_expanded,
        hl_generated=res.stats.hl_generated,
        ll_searches=res.stats.ll_searches,
        ll_expanded=res.stats.ll_expanded,
        plan_sha256=h.hexdigest(),
    )
    assert got == PINNED[name]
