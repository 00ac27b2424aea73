"""services.camera.source: what a source string names, and the file sources' frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from services.camera.source import (
    ImageFolder,
    SideBySide,
    SourceError,
    TwoDevices,
    ZedSdk,
    open_source,
    split_side_by_side,
    zed_sdk_available,
)


def _img(seed: int, w: int = 64, h: int = 32) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (h, w, 3), dtype=np.uint8)


def test_the_forms_of_a_source(tmp_path: Path) -> None:
    auto = open_source("auto")
    assert isinstance(auto, ZedSdk if zed_sdk_available() else SideBySide)
    z = open_source("zed:31234567")
    assert isinstance(z, ZedSdk) and z.serial == 31234567 and z.live
    u = open_source("uvc:2")
    assert isinstance(u, SideBySide) and u.live and u.target == 2 and u.url == "uvc:2"
    d = open_source("/dev/video4")
    assert isinstance(d, SideBySide) and d.target == 4 and d.url == "/dev/video4"
    two = open_source("v4l2:/dev/video1,3")
    assert isinstance(two, TwoDevices) and two.targets == (1, 3)
    (tmp_path / "f").mkdir()
    assert isinstance(open_source(str(tmp_path / "f")), ImageFolder)
    (tmp_path / "v.mkv").write_bytes(b"")
    v = open_source(str(tmp_path / "v.mkv"), loop=True)
    assert isinstance(v, SideBySide) and not v.live and v.loop
    for bad in ("zed:abc", "v4l2:1", str(tmp_path / "none"), "rtsp:x"):
        with pytest.raises(ValueError):
            open_source(bad)


def test_split_side_by_side() -> None:
    img = np.concatenate([_img(1), _img(2)], axis=1)
    left, right = split_side_by_side(img)
    assert np.array_equal(left, _img(1)) and np.array_equal(right, _img(2))
    with pytest.raises(SourceError, match="even width"):
        split_side_by_side(img[:, :-1])


def test_a_folder_of_pairs_or_of_side_by_side_images(tmp_path: Path) -> None:
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    for i in range(3):
        cv2.imwrite(str(pairs / f"left_{i:04d}.png"), _img(i))
        cv2.imwrite(str(pairs / f"right_{i:04d}.png"), _img(10 + i))
        cv2.imwrite(str(pairs / f"mask_{i:04d}.png"), _img(20 + i))  # asv sim render's
    src = ImageFolder(pairs)
    src.open()
    got = [src.read() for _ in range(4)]
    assert got[3] is None  # the end
    assert all(np.array_equal(f.left, _img(i)) and np.array_equal(f.right, _img(10 + i))
               for i, f in enumerate(got[:3]))  # fmt: skip
    sbs = tmp_path / "sbs"
    sbs.mkdir()
    cv2.imwrite(str(sbs / "a.png"), np.concatenate([_img(5), _img(6)], axis=1))
    looped = ImageFolder(sbs, loop=True)
    looped.open()
    for _ in range(3):
        f = looped.read()
        assert f is not None and np.array_equal(f.right, _img(6))


def test_broken_folders_are_refused(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SourceError, match="no images"):
        ImageFolder(empty).open()
    lonely = tmp_path / "lonely"
    lonely.mkdir()
    cv2.imwrite(str(lonely / "left_0000.png"), _img(1))
    with pytest.raises(SourceError, match="right_0000.png"):
        ImageFolder(lonely).open()
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "x.png").write_bytes(b"not a png")
    src = ImageFolder(junk)
    src.open()
    with pytest.raises(SourceError, match="not a readable image"):
        src.read()


def test_an_unreadable_video_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "broken.mkv"
    p.write_bytes(b"\x00" * 1000)
    with pytest.raises(SourceError, match="cannot be opened"):
        SideBySide(str(p), live=False).open()


@pytest.mark.skipif(zed_sdk_available(), reason="the ZED SDK is installed here")
def test_the_zed_source_without_its_sdk_says_so() -> None:
    with pytest.raises(SourceError, match="ZED SDK"):
        ZedSdk().open()
