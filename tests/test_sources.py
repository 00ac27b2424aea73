"""Every algorithm module names its source at the top (as PythonRobotics does): a
``Source:`` paragraph in its docstring naming the paper and section (or the other paper,
book or specification it follows)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

ALGORITHMS = [
    "mission/pcctp.py",
    "mission/problem.py",
    "mission/distances.py",
    "mission/tours.py",
    "mission/posterior.py",
    "mission/bound.py",
    "mission/search_graph.py",
    "mission/evaluate.py",
    "mission/baselines.py",
    "mission/anytime.py",
    "mission/satellite.py",
    "mission/synth.py",
    "mission/lakegraph.py",
    "offline/oracle.py",
    "services/planner/curvilinear.py",
    "services/planner/collision.py",
    "services/planner/lateral_bitstar.py",
    "services/planner/lattice.py",
    "services/planner/guide.py",
    "services/planner/session.py",
    "services/executor/paths.py",
    "services/executor/walker.py",
    "services/executor/completion.py",
    "services/executor/replan.py",
    "services/controller/mpc.py",
    "services/controller/reference.py",
    "services/controller/thrust_model.py",
    "services/controller/evasive.py",
    "services/controller/station.py",
    "services/controller/prediction.py",
    "services/perception/model.py",
    "services/perception/segment.py",
    "services/perception/waterline.py",
    "services/perception/projection.py",
    "services/perception/pipeline.py",
    "services/perception/onnx_backend.py",
    "services/camera/stereo.py",
    "services/camera/calibration.py",
    "offline/camera/calibrate.py",
    "services/sonar/detect.py",
    "services/sonar/persistence.py",
    "services/sonar/pipeline.py",
    "services/sonar/motion.py",
    "services/mapper/grid.py",
    "services/mapper/raytrace.py",
    "services/mapper/fusion.py",
    "services/mapper/mapper.py",
    "services/vehicle/mixing.py",
    "sim/boat.py",
    "sim/gps.py",
    "sim/camera.py",
    "sim/sonar_model.py",
]


def test_the_list_names_existing_modules() -> None:
    missing = [m for m in ALGORITHMS if not (ROOT / m).is_file()]
    assert not missing, missing


@pytest.mark.parametrize("module", ALGORITHMS)
def test_algorithm_module_names_its_source(module: str) -> None:
    path = ROOT / module
    assert path.is_file(), f"{module} is listed but not in this tree"
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    m = re.search(r"^Source: (.+?)(?:\n\n|\Z)", doc, flags=re.M | re.S)
    assert m, f"{module}: no 'Source:' paragraph in the module docstring"
    text = m.group(1)
    # a source is a citation: a section, a year, a book chapter or a specification
    assert re.search(r"Sec\.|\b(19|20)\d\d\b|Ch\. \d|specification|docs", text), text
