"""``trajectory-recorder``: an observer that keeps the ground-truth and the estimated poses of a run.

Ground truth arrives from the simulator as :class:`PoseStamped` messages in frame ``ground_truth``;
estimates as the SLAM plugin's :class:`PoseStamped` (source = the SLAM instance id). At the end of
the run both are written as TUM files (``t x y z qx qy qz qw``, evo's format) into the run's
output folder, and stay available as arrays to the evaluation task that ran the profile. This is
evaluation code: no algorithm reads the ground truth.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.kinds import Observer
from trenchbot.core.messages import Message, PoseStamped
from trenchbot.core.plugin import PluginConfig


class TrajectoryRecorder(Observer):
    """Keeps ground-truth and SLAM poses; writes ground_truth.tum and estimate.tum at the end."""

    name: ClassVar[str] = "trajectory-recorder"

    class Config(PluginConfig):
        ground_truth_frame: str = Field("ground_truth", description="frame id of the simulator's true poses")
        estimate_source: str = Field("slam", description="instance id whose PoseStamped are the estimate")
        write_tum: bool = Field(True, description="write the TUM files into the run's output folder")

    config: Config

    def on_configure(self) -> None:
        self.truth: list[tuple[float, float, float, float, float]] = []  # t, x, y, z, yaw
        self.estimate: list[tuple[float, float, float, float, float]] = []

    def on_message(self, source: str, message: Message) -> None:
        if not isinstance(message, PoseStamped):
            return
        row = (message.header.stamp, message.pose.x, message.pose.y, message.z, message.pose.yaw)
        if message.header.frame_id == self.config.ground_truth_frame:
            self.truth.append(row)
        elif source == self.config.estimate_source:
            self.estimate.append(row)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(truth, estimate) as (N, 5) arrays of t, x, y, z, yaw."""
        return np.asarray(self.truth, dtype=float).reshape(-1, 5), np.asarray(self.estimate, dtype=float).reshape(-1, 5)

    def on_run_end(self, summary: dict[str, Any]) -> None:
        folder = self.context.output_dir
        if not self.config.write_tum or folder is None:
            return
        from trenchbot.plugins.slam.evaluation import write_tum

        for name, rows in (("ground_truth.tum", self.truth), ("estimate.tum", self.estimate)):
            if rows:
                arr = np.asarray(rows, dtype=float)
                write_tum(folder / name, arr[:, 0], arr[:, [1, 2, 4]])


PLUGINS = [TrajectoryRecorder]
