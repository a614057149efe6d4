"""Orbbec Astra Pro depth through OpenNI2 (``astra-depth``) and UVC cameras through OpenCV (``uvc-camera``).

Depth goes through OpenNI2 and colour is plain UVC (hardware.md 3): the two streams are not
synchronised, each is stamped on arrival. ``astra-depth`` configures 320 x 240 @ 30 fps,
``PIXEL_FORMAT_DEPTH_1_MM``, and publishes :class:`~trenchbot.core.messages.DepthImage` in metres
(0 = no return) in the optical frame. It needs the ``openni`` package (extra ``depth``) *and*
Orbbec's OpenNI2 redistributable (``libOpenNI2.so`` plus ``OpenNI2/Drivers/liborbbec.so``, a vendor
download); ``params.redist`` (or ``$OPENNI2_REDIST``) names its folder. Without either, configure
fails with a :class:`~trenchbot.core.errors.DeviceError` that says what to install.

``backend: fake`` swaps OpenNI2 for :class:`FakeDepthBackend`, which synthesises uint16 depth of
a trench (floor, two walls, a cable bracket) so the rest of the driver runs without hardware.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from typing import Any, ClassVar, Literal, Protocol

import numpy as np
from pydantic import Field
from trenchbot.core.errors import DeviceDisconnected, DeviceError, DeviceNotFound, DeviceTimeout
from trenchbot.core.messages import CameraIntrinsics, DepthImage, Header, Image
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.sensors.threaded import ThreadedDevice

OPENNI_HELP = (
    "install the Python bindings (pip install 'trenchbot[depth]', i.e. openni) and Orbbec's OpenNI2 SDK "
    "(vendor download); set params.redist or $OPENNI2_REDIST to its Redist folder, the one holding "
    "libOpenNI2.so and OpenNI2/Drivers/liborbbec.so"
)


class DepthBackend(Protocol):
    def open(self) -> None: ...
    def read(self, timeout: float) -> np.ndarray | None:
        """One uint16 frame in millimetres (rows x cols), or None after ``timeout`` seconds."""
        ...
    def close(self) -> None: ...


class OpenNIBackend:
    """Depth from an OpenNI2 device (the ``openni`` package's ctypes bindings)."""

    def __init__(self, redist: str | None, width: int, height: int, fps: int) -> None:
        self.redist = redist or os.environ.get("OPENNI2_REDIST") or os.environ.get("OPENNI2_REDIST64")
        self.width, self.height, self.fps = width, height, fps
        self._openni: Any = None
        self._device: Any = None
        self._stream: Any = None

    def open(self) -> None:
        try:
            from openni import openni2, utils
        except ImportError:
            raise DeviceError(f"astra-depth: the openni package is missing: {OPENNI_HELP}") from None
        try:
            if self.redist:
                openni2.initialize(self.redist)
            else:
                openni2.initialize()
        except utils.InitializationError as exc:
            where = self.redist or "the default library paths (., /lib, /usr/lib, /usr/local/lib, /lib64)"
            reason = " ".join(str(exc).split())
            raise DeviceNotFound(f"astra-depth: OpenNI2 could not be loaded from {where} ({reason}): {OPENNI_HELP}") from None
        self._openni = openni2
        try:
            self._device = openni2.Device.open_any()
            stream = self._device.create_depth_stream()
            if stream is None:
                raise DeviceNotFound("astra-depth: the OpenNI2 device has no depth sensor")
            stream.configure_mode(self.width, self.height, self.fps, openni2.PIXEL_FORMAT_DEPTH_1_MM)
            stream.start()
            self._stream = stream
        except utils.OpenNIError as exc:
            self.close()
            raise DeviceNotFound(
                f"astra-depth: no OpenNI2 depth camera opened (Astra Pro depth is USB 2BC5:0403; check lsusb and "
                f"udev rules): {' '.join(str(exc).split())}"
            ) from None

    def read(self, timeout: float) -> np.ndarray | None:
        openni2 = self._openni
        if self._stream is None:
            raise DeviceDisconnected("astra-depth: stream is not open")
        try:
            ready = openni2.wait_for_any_stream([self._stream], timeout)
            if ready is None:
                return None
            frame = self._stream.read_frame()
            data = np.frombuffer(frame.get_buffer_as_uint16(), dtype=np.uint16)
            return data.reshape(frame.height, frame.width).copy()
        except Exception as exc:  # the bindings raise OpenNIError and ctypes errors alike
            raise DeviceDisconnected(f"astra-depth: reading a frame failed: {exc}") from None

    def close(self) -> None:
        for action in (lambda: self._stream.stop(), lambda: self._device.close(), lambda: self._openni.unload()):
            with contextlib.suppress(Exception):
                action()
        self._stream = self._device = None
        self._openni = None


class FakeDepthBackend:
    """Synthetic depth of a trench seen by a forward camera: floor, walls, a bracket; uint16 mm at ``fps``."""

    def __init__(self, width: int, height: int, fps: int, intrinsics: CameraIntrinsics, seed: int = 0) -> None:
        self.width, self.height, self.fps = width, height, fps
        self.k = intrinsics
        self.rng = np.random.default_rng(seed)
        self.frames = 0
        self.unplugged = False
        self._next = 0.0
        self._base = self._render()

    def _render(self) -> np.ndarray:
        k = self.k
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        x = (u - k.cx) / k.fx  # right, per metre of depth
        y = (v - k.cy) / k.fy  # down
        cam_h, half_w = 0.25, 0.5
        with np.errstate(divide="ignore", invalid="ignore"):
            floor = np.where(y > 1e-6, cam_h / y, np.inf)
            walls = np.where(np.abs(x) > 1e-6, half_w / np.abs(x), np.inf)
            depth = np.minimum(floor, walls)
            bracket = (x > 0.25) & (x < 0.45) & (y > -0.1) & (y < 0.05)
            depth = np.where(bracket, np.minimum(depth, 1.5), depth)
        depth = np.where(depth > 8.0, 0.0, depth)
        return depth

    def open(self) -> None:
        self._next = time.monotonic()

    def read(self, timeout: float) -> np.ndarray | None:
        if self.unplugged:
            raise DeviceDisconnected("astra-depth (fake): device unplugged")
        wait = self._next - time.monotonic()
        if wait > timeout:
            time.sleep(timeout)
            return None
        if wait > 0:
            time.sleep(wait)
        self._next = max(self._next + 1.0 / self.fps, time.monotonic())
        depth = self._base * (1.0 + self.rng.normal(0.0, 0.005, self._base.shape))
        depth[self.rng.random(depth.shape) < 0.02] = 0.0
        self.frames += 1
        return np.clip(np.rint(depth * 1000.0), 0, 65535).astype(np.uint16)

    def close(self) -> None:
        pass


class AstraDepth(ThreadedDevice):
    """Orbbec Astra Pro depth via OpenNI2 (extra 'depth'): 320x240 @ 30 fps DepthImage in metres."""

    name: ClassVar[str] = "astra-depth"

    class Config(PluginConfig):
        redist: str | None = Field(None, description="folder with libOpenNI2.so (default: $OPENNI2_REDIST)")
        backend: Literal["openni", "fake"] = "openni"
        width: int = Field(320, gt=0)
        height: int = Field(240, gt=0)
        fps: int = Field(30, gt=0)
        hfov_deg: float = Field(58.4, gt=0, lt=180, description="Astra Pro depth field of view")
        vfov_deg: float = Field(45.5, gt=0, lt=180)
        range_min: float = Field(0.6, ge=0)
        range_max: float = Field(8.0, gt=0)
        frame_timeout_s: float = Field(2.0, gt=0, description="no frame this long -> DeviceTimeout")
        frame_id: str = "camera_depth_optical"

    config: Config

    def make_backend(self) -> DepthBackend:
        c = self.config
        if c.backend == "fake":
            seed = int(self.context.rng(self.instance_id).integers(0, 2**31))
            return FakeDepthBackend(c.width, c.height, c.fps, self.intrinsics, seed)
        return OpenNIBackend(c.redist, c.width, c.height, c.fps)

    def on_configure(self) -> None:
        self._init_worker_state()
        c = self.config
        self.intrinsics = CameraIntrinsics.from_fov(c.width, c.height, c.hfov_deg, c.vfov_deg)
        self.backend: DepthBackend | None = None
        backend = self.make_backend()
        backend.open()
        self.backend = backend

    def on_activate(self) -> None:
        self.start_worker()

    def on_close(self) -> None:
        self.stop_worker()
        if getattr(self, "backend", None) is not None:
            assert self.backend is not None
            self.backend.close()
            self.backend = None

    def run_worker(self, stop: threading.Event) -> None:
        c = self.config
        assert self.backend is not None
        last = time.monotonic()
        while not stop.is_set():
            frame = self.backend.read(0.1)
            if frame is None:
                if time.monotonic() - last > c.frame_timeout_s:
                    raise DeviceTimeout(f"depth {self.instance_id!r}: no depth frame for {c.frame_timeout_s:.1f} s")
                continue
            last = time.monotonic()
            if frame.shape != (c.height, c.width):
                raise DeviceError(
                    f"depth {self.instance_id!r}: frame is {frame.shape[1]}x{frame.shape[0]}, configured {c.width}x{c.height}"
                )
            self.publish(
                DepthImage(
                    Header(self.context.clock.now(), c.frame_id),
                    frame.astype(np.float32) / 1000.0,
                    self.intrinsics,
                    range_min=c.range_min,
                    range_max=c.range_max,
                )
            )


# --------------------------------------------------------------------------- UVC colour / infrared


class FakeCapture:
    """Stands in for ``cv2.VideoCapture``: BGR frames with a moving gradient."""

    def __init__(self, width: int, height: int, fps: float) -> None:
        self.width, self.height, self.fps = width, height, fps
        self.count = 0
        self._next = time.monotonic()

    def isOpened(self) -> bool:
        return True

    def read(self) -> tuple[bool, np.ndarray | None]:
        wait = self._next - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        self._next = max(self._next + 1.0 / self.fps, time.monotonic())
        self.count += 1
        row = (np.arange(self.width) + self.count) % 256
        frame = np.repeat(np.repeat(row[None, :, None], self.height, axis=0), 3, axis=2).astype(np.uint8)
        return True, frame

    def release(self) -> None:
        pass


class UvcCamera(ThreadedDevice):
    """A UVC camera (Astra Pro colour, HD or IR camera) via OpenCV V4L2 (extra 'camera'): rgb8 Image."""

    name: ClassVar[str] = "uvc-camera"

    class Config(PluginConfig):
        device: int | str = Field(0, description="V4L2 index or /dev/videoN")
        backend: Literal["opencv", "fake"] = "opencv"
        width: int = Field(640, gt=0)
        height: int = Field(480, gt=0)
        fps: float = Field(30.0, gt=0)
        frame_timeout_s: float = Field(2.0, gt=0)
        frame_id: str = "camera_color_optical"

    config: Config

    def open_capture(self) -> Any:
        c = self.config
        if c.backend == "fake":
            return FakeCapture(c.width, c.height, c.fps)
        try:
            import cv2
        except ImportError:
            raise DeviceError(
                "uvc-camera needs OpenCV: pip install 'trenchbot[camera]' (opencv-python-headless)"
            ) from None
        cap = cv2.VideoCapture(c.device, cv2.CAP_V4L2)
        if not cap.isOpened():
            raise DeviceNotFound(f"uvc-camera: cannot open video device {c.device!r} (V4L2)")
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, c.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, c.height)
        cap.set(cv2.CAP_PROP_FPS, c.fps)
        return cap

    def on_configure(self) -> None:
        self._init_worker_state()
        self.capture: Any = None
        self.capture = self.open_capture()

    def on_activate(self) -> None:
        self.start_worker()

    def on_close(self) -> None:
        self.stop_worker()
        if getattr(self, "capture", None) is not None:
            self.capture.release()
            self.capture = None

    def run_worker(self, stop: threading.Event) -> None:
        c = self.config
        last = time.monotonic()
        while not stop.is_set():
            ok, frame = self.capture.read()
            if not ok or frame is None:
                if time.monotonic() - last > c.frame_timeout_s:
                    raise DeviceDisconnected(f"camera {self.instance_id!r}: no frame from {c.device!r} for {c.frame_timeout_s:.1f} s")
                stop.wait(0.01)
                continue
            last = time.monotonic()
            rgb = np.ascontiguousarray(frame[..., ::-1]) if frame.ndim == 3 else frame
            self.publish(Image(Header(self.context.clock.now(), c.frame_id), rgb, "rgb8" if frame.ndim == 3 else "mono8"))


PLUGINS = [AstraDepth, UvcCamera]
