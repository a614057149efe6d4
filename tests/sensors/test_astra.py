"""Astra Pro depth (OpenNI2) and UVC cameras: clear errors without the vendor runtime, the fake backends."""

from __future__ import annotations

import numpy as np
import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import DeviceError
from trenchbot.core.messages import DepthImage
from trenchbot.plugins.sensors.astra import AstraDepth, UvcCamera

from .helpers import drain


def test_missing_openni_runtime_says_what_to_install(tmp_path) -> None:
    dev = AstraDepth({"redist": str(tmp_path)}, context=RuntimeContext())
    with pytest.raises(DeviceError) as info:
        dev.configure()
    text = str(info.value)
    assert "\n" not in text and "openni" in text and "libOpenNI2.so" in text
    assert "Traceback" not in text
    dev.close()


def test_missing_opencv_says_what_to_install() -> None:
    pytest.importorskip("numpy")
    try:
        import cv2  # noqa: F401
    except ImportError:
        dev = UvcCamera({}, context=RuntimeContext())
        with pytest.raises(DeviceError, match=r"trenchbot\[camera\]"):
            dev.configure()
        dev.close()
    else:
        pytest.skip("OpenCV is installed; the missing-package path cannot be shown")


def test_fake_depth_is_a_trench_in_metres(wall_context: RuntimeContext) -> None:
    dev = AstraDepth({"backend": "fake"}, context=wall_context)
    try:
        dev.setup()
        frames = drain(dev, lambda got: len(got) >= 2)
    finally:
        dev.close()
    frame: DepthImage = frames[-1]
    assert frame.depth.shape == (240, 320) and frame.depth.dtype == np.float32
    valid = frame.depth > 0
    assert 0.8 < valid.mean() < 1.0
    assert float(frame.depth[valid].min()) > 0.4 and float(frame.depth.max()) <= 8.0
    assert frame.intrinsics.fx == pytest.approx(160 / np.tan(np.radians(58.4 / 2)))
    assert frame.header.frame_id == "camera_depth_optical"
