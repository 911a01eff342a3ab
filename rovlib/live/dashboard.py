"""A live view of the closed loop for notebooks: the camera with its tracked features, and the
setpoints against the measured and true heading, surge and distance (the paper's Figs 15–20),
redrawn every few loops while ``rovlib.live.loop.run`` flies.

Pass an instance as ``on_loop``: ``loop.run(scenario, on_loop=LiveView())``.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from rovlib.calibration.rectification import project_points

PANELS = (("heading", "heading [deg]", "heading_setpoint_deg", "heading_deg", "compass_deg"),
          ("surge", "surge [m/s]", "surge_setpoint_m_s", "surge_m_s", "surge_filtered_m_s"),
          ("distance", "distance [m]", "distance_setpoint_m", "distance_m",
           "distance_filtered_m"))


def tracked_pixels(pilot) -> np.ndarray:
    """Pixels (N x 2) in the raw left image of the features the vision method holds now."""
    vision = getattr(pilot, "vision", None)
    frame = getattr(vision, "_previous", None)
    points = getattr(frame, "normalised", None)
    if points is None or not len(points):
        return np.empty((0, 2))
    c = vision.calibration
    # normalised rectified coordinates -> rays in the real left camera (R1ᵀ) -> its lens
    rays = np.column_stack([points, np.ones(len(points))]) @ np.asarray(c.R1, float)
    return project_points(c, rays, 0)


class LiveView:
    """``on_loop`` callback drawing the run so far every ``every`` loops (and at ``close``)."""

    def __init__(self, every: int = 10, show: bool = True):
        self.every = max(1, int(every))
        self.show = show
        self.rows: list[dict] = []
        self.fig = plt.figure(figsize=(12, 6.5))
        grid = self.fig.add_gridspec(3, 2, width_ratios=(1.1, 1.4))
        self.camera_ax = self.fig.add_subplot(grid[:, 0])
        self.axes = [self.fig.add_subplot(grid[i, 1]) for i in range(3)]
        self.image = None
        self.points = self.camera_ax.plot([], [], "o", ms=3, mfc="none", mec="lime")[0]
        self.camera_ax.set_axis_off()
        self.lines = []
        for ax, (_, label, *_columns) in zip(self.axes, PANELS):
            self.lines.append((ax.plot([], [], "k--", lw=1, label="setpoint")[0],
                               ax.plot([], [], lw=1.2, label="true")[0],
                               ax.plot([], [], lw=0.8, alpha=0.8, label="measured")[0]))
            ax.set_ylabel(label, fontsize=8)
            ax.legend(fontsize=7, loc="upper right")
        self.axes[-1].set_xlabel("time [s]")
        self._handle = None
        self.draws = 0

    def __call__(self, row: dict, frame, pilot) -> None:
        self.rows.append(row)
        if frame is not None and frame.left is not None:
            if self.image is None:
                self.image = self.camera_ax.imshow(frame.left, cmap="gray", vmin=0, vmax=255)
            else:
                self.image.set_data(frame.left)
            pixels = tracked_pixels(pilot)
            self.points.set_data(pixels[:, 0], pixels[:, 1])
            self.camera_ax.set_title(f"t = {row['t']:.1f} s, {len(pixels)} features — "
                                     f"{row['status'][:40]}", fontsize=8)
        if len(self.rows) % self.every == 0:
            self.draw()

    def column(self, name: str) -> np.ndarray:
        return np.array([r[name] for r in self.rows], float)

    def draw(self) -> None:
        t = self.column("t")
        for (name, _, setpoint, true, measured), lines, ax in zip(PANELS, self.lines, self.axes):
            values = [self.column(c) for c in (setpoint, true, measured)]
            if name == "heading":  # the compass wraps at 360: show it next to the true heading
                values[2] = values[1] + (values[2] - values[1] + 180) % 360 - 180
            for line, v in zip(lines, values):
                line.set_data(t, v)
            ax.relim()
            ax.autoscale_view()
        self.draws += 1
        if self.show:
            from IPython.display import display

            if self._handle is None:
                self._handle = display(self.fig, display_id=True)
            else:
                self._handle.update(self.fig)

    def close(self) -> plt.Figure:
        """Draw the last state and return the figure (for ``plots.savefig``)."""
        self.draw()
        plt.close(self.fig)
        return self.fig
