"""Per-host extras (pyproject.toml): each host's extra, with the base dependencies,
covers every third-party module its processes import (transitively, read from the source
by tools/importgraph.py), and the Atom's does not install torch; an optional feature's
extra (ray), with its host's, covers the modules of the feature, which no host needs."""

from __future__ import annotations

import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

from tools.importgraph import module_graph

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
FIRST, THIRD = module_graph(ROOT)
ATOM = ("vehicle", "controller", "sonar", "mapper", "planner", "executor", "webui", "recorder")
JETSON = ("perception", "camera")

# What each host runs: module names, or a prefix ending in "." for every module under it.
HOSTS = {
    "atom": ["common.router", "common.cli", *(f"services.{s}.node" for s in ATOM)],
    "jetson": ["common.router", *(f"services.{s}.node" for s in JETSON)],
    "sim": ["sim."],
    "offline": ["mission.", "offline."],
}


def _name(requirement: str) -> str:
    for sep in "<>=!~[; ":
        requirement = requirement.split(sep)[0]
    return requirement.strip().lower()


# Optional features: extra -> (the host it is installed beside, its modules). They import
# the extra's packages only when the feature is asked for (and name the extra without
# them), so a host's check leaves them out and the feature's check covers them.
FEATURES = {"ray": ("sim", ["sim.campaign.raypool"])}
FEATURE_MODULES = frozenset(m for _, mods in FEATURES.values() for m in mods)


def closure(roots: list[str], skip: frozenset[str] = frozenset()) -> set[str]:
    todo = [m for r in roots for m in FIRST if m == r or (r.endswith(".") and m.startswith(r))]
    seen: set[str] = set()
    while todo:
        m = todo.pop()
        if m not in seen and m not in skip:
            seen.add(m)
            todo.extend(FIRST[m])
    return seen


# Vendor SDKs that no package index has: the ZED SDK's Python module (Stereolabs' installer
# puts it on the Jetson; services.camera.source imports it only when it is there).
VENDOR_SDKS = {"pyzed"}


def distributions(modules: set[str]) -> set[str]:
    dist = packages_distributions()
    tops = set().union(*(THIRD[m] for m in modules)) if modules else set()
    tops -= VENDOR_SDKS
    missing = sorted(t for t in tops if t not in dist)
    assert not missing, f"imported but not installed: {missing}"
    return {d.lower() for t in tops for d in dist[t]}


def declared(extra: str) -> set[str]:
    base = {_name(r) for r in PYPROJECT["dependencies"]}
    return base | {_name(r) for r in PYPROJECT["optional-dependencies"][extra]}


@pytest.mark.parametrize("host", sorted(HOSTS))
def test_each_hosts_extra_covers_what_its_processes_import(host: str) -> None:
    modules = closure(HOSTS[host], skip=FEATURE_MODULES)
    assert modules, f"{host}: no module found for {HOSTS[host]}"
    need = distributions(modules)
    assert need <= declared(host), f"{host} lacks {sorted(need - declared(host))}"


@pytest.mark.parametrize("feature", sorted(FEATURES))
def test_each_features_extra_covers_its_modules_and_no_host_installs_it(feature: str) -> None:
    host, roots = FEATURES[feature]
    modules = closure(roots)
    assert set(roots) <= modules, f"{feature}: no module found for {roots}"
    own = {_name(r) for r in PYPROJECT["optional-dependencies"][feature]}
    need = distributions(modules)
    assert need <= declared(host) | own, f"{feature} lacks {sorted(need - declared(host) - own)}"
    for h in HOSTS:
        assert not own & declared(h), f"{h}'s extra installs {sorted(own & declared(h))}"


def test_the_atom_installs_no_torch_and_imports_none() -> None:
    assert "torch" not in declared("atom")
    assert "torch" not in distributions(closure(HOSTS["atom"]))


def test_every_declared_dependency_is_imported_somewhere() -> None:
    used = distributions(set(FIRST))
    extras = PYPROJECT["optional-dependencies"]
    runtime = {_name(r) for k, v in extras.items() if k not in ("test", "all") for r in v}
    runtime |= {_name(r) for r in PYPROJECT["dependencies"]}
    # onnx: torch.onnx.export loads it (asv perception export, the onnx backend's cache);
    # websockets: uvicorn's WebSocket protocol (ws="websockets" in the webui);
    # zstandard: the mcap library's zstd chunks (mcap imports it, the recorder does not).
    unused = sorted(runtime - used - {"onnx", "websockets", "zstandard"})
    assert not unused, f"declared but never imported: {unused}"
