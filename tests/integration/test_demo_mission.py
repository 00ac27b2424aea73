"""``asv demo`` as ``make demo`` runs it: the offline half, then the quick mission (the
example lake's start → T4 → start) executed by the whole onboard stack against the
bundled scenario (a rock breaking the surface on the way to T4, a submerged one, wind,
tree cover at the launch) at 2x. Marker ``mission`` (``make test-mission``): ~11 wall
min, and the whole stack needs the machine to itself (at 4x the camera falls behind
and the boat hits the rock)."""

from __future__ import annotations

import json

import pytest
from support.helpers import run_asv

pytestmark = [pytest.mark.mission, pytest.mark.timeout(1500)]


def test_make_demo_completes_the_quick_mission(tmp_path) -> None:  # noqa: ANN001
    out = tmp_path / "out"
    r = run_asv("demo", "--out", str(out), timeout=1400.0)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-2000:])
    report = json.loads((out / "mission" / "report.json").read_text())
    assert report["completed"] is True, report["status"]
    assert report["targets_sampled"] == report["targets_reachable"] != []
    assert report["collisions"] == 0 and report["interventions"] == 0
    assert report["time_scale"] == 2.0
    assert (out / "mission" / "report.md").exists() and (out / "mission" / "report.png").exists()
    assert "dashboard http://127.0.0.1:" in r.stdout
    assert "mission completed" in r.stdout  # the summary's first line
