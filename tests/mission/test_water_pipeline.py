"""Synthetic Sentinel-2 stack → water probability: recovered close to the truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import ndimage

from mission.satellite import water_probability
from mission.synth import synth_lake


def test_recovered_probability_matches_truth(tmp_path: Path) -> None:
    lake = synth_lake(tmp_path / "lake", seed=4, size_px=200, n_dates=6)
    prob, n_valid, transform, crs = water_probability(lake.scene_dirs)
    assert prob.shape == lake.truth.shape and transform == lake.transform
    assert str(crs).endswith("32632")
    truth = lake.truth
    wet = truth > 0.5
    shore = ndimage.binary_dilation(wet, iterations=2) & ~ndimage.binary_erosion(wet, iterations=2)
    sel = (truth > 0) | shore
    mae = float(np.abs(prob - truth)[sel].mean())
    assert mae < 0.05, mae  # the acceptance figure
    r, c = lake.strait_pixels[:, 0], lake.strait_pixels[:, 1]
    assert 0.2 < float(prob[r, c].mean()) < 0.8  # the strait opens on some dates only
    assert n_valid.max() <= len(lake.scene_dirs) and n_valid.min() >= 0
