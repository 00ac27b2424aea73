"""``asv demo --mission none``: the offline pipeline on the example lake, then the bundled
simulator stack's processes (``common/stacks/sim.toml``) on free loopback ports with a
random vehicle id (so it runs beside ``asv up --sim`` and beside a parallel test run),
the status table and a map snapshot. ``make demo`` itself (the quick mission, ~11 min) is
tests/integration/test_demo_mission.py's, in ``make test-mission``."""

from __future__ import annotations

import cv2
from support.helpers import run_asv

ONBOARD = ("sim", "vehicle", "perception", "sonar", "mapper", "planner", "webui")


def test_asv_demo_plans_runs_the_sim_stack_and_maps(tmp_path) -> None:  # noqa: ANN001
    out = tmp_path / "out"
    r = run_asv("demo", "--mission", "none", "--duration", "10", "--out", str(out), timeout=240.0)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "router tcp/127.0.0.1:7447" not in r.stdout and "vehicle heron" not in r.stdout
    for f in ("example-lake.graph.json", "example-lake.policy.json", "example-lake.policy.png"):
        assert (out / f).stat().st_size > 0, f
    rows = {
        line.split("│")[1].strip(): line.split("│")[2].strip()
        for line in r.stdout.splitlines()
        if line.startswith("│") and line.split("│")[1].strip()
    }
    for name in ONBOARD:
        assert rows.get(name) == "ok", (name, rows)
    # No executor gives the planner a global path yet: the planner idles, so the
    # controller has no local path: it holds, and says so.
    assert rows.get("controller") == "degraded" and "local" in r.stdout
    # the dashboard's base map: the example lake's tiles, and the page's address
    from common.mbtiles import MBTiles

    with MBTiles(out / "lake.mbtiles") as mb:
        assert mb.count() > 0 and mb.metadata()["format"] == "png"
    assert "dashboard  http://127.0.0.1:" in r.stdout
    assert (out / "webui" / "operator-token").stat().st_mode & 0o077 == 0
    img = cv2.imread(str(out / "map.png"))
    assert img is not None and img.shape[0] > 100 and img.shape[1] > 100
    assert "wrote " in r.stdout and "free cells" in r.stdout
