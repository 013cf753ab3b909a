"""An animation of a run seen from above: arrays in, a GIF (or MP4) out.

Each frame shows, on the left, the whole run (the path, the trail of ``/odom`` so far, the
reference as an arrow, the vehicle to scale) and, on the right, a close-up that follows the
vehicle (the casters swivelling through a corner, as in the paper's Fig. 11), with the position
error up to the current time in a panel below. The shapes come from
:func:`asoc_ugv_control.scene.vehicle_parts`, the one geometry of the vehicle that the live view
shares. The chassis outline is drawn last in :data:`CHASSIS_EDGE` (a colour nothing else uses),
so that a test can find the vehicle in a frame's pixels.

Cost: the axes, ticks, the path and the whole error curve are drawn once; each frame redraws
only what moves (blitting on matplotlib's Agg canvas) and maps its pixels onto one palette made
from the first frame, then Pillow writes the GIF (the library behind matplotlib's ``PillowWriter``,
which would redraw the whole figure for every frame: 5 times slower). About 25 ms of CPU per frame.

Timing: frame k shows the run at ``t_0 + k * speedup / fps`` [s of the run] and lasts ``1 / fps``
[s]; ``duration`` [s] instead sets ``speedup = (t_end - t_0) / duration``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from asoc_ugv_sim.params import VehicleParams

from .scene import chassis_box, footprint, vehicle_parts

__all__ = [
    "CHASSIS_EDGE",
    "AnimationError",
    "AnimationInfo",
    "RunArrays",
    "frame_times",
    "write_animation",
]

CHASSIS_EDGE = "#e6007e"  # chassis outline (magenta); no other artist uses it
_CHASSIS_FILL = "#f6d5e8"
_CASTER = "#555555"
_WHEEL = "#111111"
_TRAIL = "#1f77b4"
_PATH = "#9a9a9a"
_REFERENCE = "#2ca02c"
_ERROR = "#d62728"


class AnimationError(ValueError):
    """The animation cannot be made (bad timing options, too few samples, not a .gif path)."""


@dataclass(frozen=True)
class RunArrays:
    """What an animation shows, sampled at the same times ``t``.

    ``alpha`` None draws every caster along the body heading; ``path_xy`` None draws no path.
    """

    t: np.ndarray  # (T,) [s]
    pose: np.ndarray  # (T, 3) X [m], Y [m], phi [rad] (odometry)
    pose_d: np.ndarray  # (T, 3) the reference pose
    error: np.ndarray  # (T,) position error [m]
    params: VehicleParams
    alpha: np.ndarray | None = None  # (T, n) absolute caster headings [rad], unwrapped
    path_xy: np.ndarray | None = None  # (P, 2) the path's points [m]
    title: str = ""


@dataclass(frozen=True)
class AnimationInfo:
    """What was written: the file, its frames and where the overview's data land in its pixels."""

    path: Path
    frame_times: np.ndarray  # (N,) [s of the run] shown by each frame
    fps: float
    size_px: tuple[int, int]  # (width, height)
    overview_to_pixel: Callable[[np.ndarray], np.ndarray]  # (K, 2) odom [m] -> (K, 2) (column, row) [px]
    overview_box_px: tuple[int, int, int, int]  # overview axes: column0, row0, column1, row1 [px]


def frame_times(
    t0: float, t1: float, fps: float, *, speedup: float | None = None, duration: float | None = None
) -> np.ndarray:
    """Return the times [s of the run] of the frames (module docstring).

    Raises
    ------
    AnimationError
        fps, speedup or duration not > 0, or both speedup and duration given.
    """
    if not (math.isfinite(fps) and fps > 0):
        msg = f"fps must be > 0, got {fps!r}"
        raise AnimationError(msg)
    if speedup is not None and duration is not None:
        msg = "give speedup or duration, not both"
        raise AnimationError(msg)
    span = max(0.0, float(t1) - float(t0))
    if duration is not None:
        if not (math.isfinite(duration) and duration > 0):
            msg = f"duration must be > 0 [s], got {duration!r}"
            raise AnimationError(msg)
        speedup = span / duration if span > 0 else 1.0
    speedup = 1.0 if speedup is None else float(speedup)
    if not (math.isfinite(speedup) and speedup > 0):
        msg = f"speedup must be > 0, got {speedup!r}"
        raise AnimationError(msg)
    step = speedup / fps  # [s of the run] per frame
    count = math.floor(span / step + 1e-9) + 1
    return float(t0) + step * np.arange(count)


def _interp(t: np.ndarray, tt: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column of ``values`` (T, K) from ``tt`` to ``t``."""
    return np.column_stack([np.interp(t, tt, values[:, k]) for k in range(values.shape[1])])


def _limits(run: RunArrays, margin: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """Equal-aspect-friendly limits [m] of the overview: every point shown, plus ``margin``."""
    pts = [run.pose[:, :2], run.pose_d[:, :2]]
    if run.path_xy is not None and len(run.path_xy):
        pts.append(np.asarray(run.path_xy)[:, :2])
    allp = np.vstack(pts)
    lo, hi = allp.min(axis=0) - margin, allp.max(axis=0) + margin
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def _arrow(pose: np.ndarray, length: float) -> np.ndarray:
    """Outline (7, 2) [m] of an arrow of ``length`` from ``pose`` (x, y, heading) along its heading."""
    w, head = 0.12 * length, 0.35 * length
    local = np.array([[0, -w / 2], [length - head, -w / 2], [length - head, -w * 1.6], [length, 0],
                      [length - head, w * 1.6], [length - head, w / 2], [0, w / 2]])  # fmt: skip
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return local @ np.array([[c, s], [-s, c]]) + pose[:2]


_PALETTE_COLOURS = 64  # GIF palette size (255 at most); the key colours are kept exactly


def _key_colours() -> list[str]:
    return [CHASSIS_EDGE, _CHASSIS_FILL, _CASTER, _WHEEL, _TRAIL, _PATH, _REFERENCE, _ERROR, "#ffffff", "#000000"]


class _Frames:
    """The figure of an animation: static background drawn once, moving artists redrawn per frame."""

    def __init__(self, run: RunArrays, *, dpi: float, chase_half_width: float | None) -> None:
        import matplotlib as mpl  # noqa: PLC0415 (lazy: matplotlib is slow to import)

        mpl.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415

        self.run = run
        self.t = np.asarray(run.t, dtype=float)
        self.error_mm = 1e3 * np.asarray(run.error, dtype=float)
        size = max(chassis_box(run.params)[1])  # [m]
        self.half = chase_half_width or 1.5 * size
        self.arrow_len = 0.6 * size
        self.plt = plt
        self.fig = plt.figure(figsize=(8.0, 4.5), dpi=dpi)
        self.ax = self.fig.add_axes((0.06, 0.30, 0.44, 0.58))
        self.zoom = self.fig.add_axes((0.56, 0.30, 0.40, 0.58))
        self.err_ax = self.fig.add_axes((0.06, 0.08, 0.90, 0.14))
        self.moving: list[Any] = []
        self._draw_axes(margin=size)
        self.trails = [self._add(a.plot([], [], color=_TRAIL, lw=1.2, zorder=2)[0]) for a in (self.ax, self.zoom)]
        self.refs = [self._add(self._polygon(a, 7, fc=_REFERENCE, alpha=0.8, zorder=5)) for a in (self.ax, self.zoom)]
        self.vehicles = [self._vehicle(self.ax, edge_width=1.5), self._vehicle(self.zoom, edge_width=2.0)]
        (self.err_line,) = self.err_ax.plot([], [], color=_ERROR, lw=1.2)
        (self.err_now,) = self.err_ax.plot([], [], "o", color=_ERROR, ms=3)
        self.heading = self.fig.text(0.06, 0.955, "", fontsize=9, ha="left", va="center")
        for artist in (self.err_line, self.err_now, self.heading):
            self._add(artist)
        self.fig.canvas.draw()
        self.background = self.fig.canvas.copy_from_bbox(self.fig.bbox)
        self.palette: Any = None

    def _add(self, artist: Any) -> Any:
        artist.set_animated(True)  # left out of the background, drawn by frame()
        self.moving.append(artist)
        return artist

    @staticmethod
    def _polygon(ax: Any, corners: int, **style: Any) -> Any:
        from matplotlib.patches import Polygon  # noqa: PLC0415

        return ax.add_patch(Polygon(np.zeros((corners, 2)), closed=True, ec="none", **style))

    def _vehicle(self, ax: Any, *, edge_width: float) -> list[Any]:
        """Patches of the parts, in the order of vehicle_parts: chassis fill, casters and wheels, outline last."""
        n = self.run.params.n_casters
        fill = self._add(self._polygon(ax, 4, fc=_CHASSIS_FILL, zorder=3))
        parts = [self._add(self._polygon(ax, 4, fc=_CASTER if k % 3 == 0 else _WHEEL, zorder=4)) for k in range(3 * n)]
        edge = self._add(self._polygon(ax, 4, fc="none", zorder=6))
        edge.set(edgecolor=CHASSIS_EDGE, linewidth=edge_width)
        return [fill, *parts, edge]

    def _draw_axes(self, margin: float) -> None:
        run, ax, zoom, err_ax = self.run, self.ax, self.zoom, self.err_ax
        xlim, ylim = _limits(run, margin)
        ax.set(xlim=xlim, ylim=ylim, aspect="equal")
        ax.set_title("run: path, trail, reference; X, Y [m]", fontsize=8)
        zoom.set(xlim=(-self.half, self.half), ylim=(-self.half, self.half), aspect="equal", xticks=[], yticks=[])
        zoom.set_title("following the vehicle", fontsize=8)
        # The close-up moves with the vehicle: no ticks, a scale bar of 0.5 m in axes coordinates.
        bar = 0.5 / (2.0 * self.half)
        zoom.plot([0.04, 0.04 + bar], [0.05, 0.05], color="k", lw=2, transform=zoom.transAxes)
        zoom.text(0.04 + bar / 2, 0.07, "0.5 m", ha="center", fontsize=7, transform=zoom.transAxes)
        ax.grid(alpha=0.25, lw=0.5)
        ax.tick_params(labelsize=7)
        if run.path_xy is not None and len(run.path_xy):
            ax.plot(run.path_xy[:, 0], run.path_xy[:, 1], "--", color=_PATH, lw=1.0, zorder=1)
            self._add(zoom.plot(run.path_xy[:, 0], run.path_xy[:, 1], "--", color=_PATH, lw=1.0, zorder=1)[0])
        err_ax.plot(self.t, self.error_mm, color=_ERROR, lw=0.5, alpha=0.25)
        err_ax.set_xlim(self.t[0], self.t[-1])
        top = float(np.nanmax(self.error_mm)) if self.error_mm.size else 1.0
        err_ax.set_ylim(0.0, max(1e-3, 1.1 * top))
        err_ax.set_ylabel("error [mm]", fontsize=7)
        err_ax.set_xlabel("time [s]", fontsize=7, labelpad=1)
        err_ax.tick_params(labelsize=7)
        err_ax.grid(alpha=0.25, lw=0.5)

    def frame(self, tk: float, pose: np.ndarray, pose_d: np.ndarray, alpha: np.ndarray) -> Any:
        """Draw the run at time ``tk`` [s] (vehicle at ``pose``, reference at ``pose_d``) as a palette image."""
        from PIL import Image  # noqa: PLC0415

        run, t = self.run, self.t
        corners = [footprint(p) for p in vehicle_parts(run.params, pose, alpha)]
        corners.append(corners[0])  # the outline (last patch) shares the chassis' corners with the fill
        upto = int(np.searchsorted(t, tk, side="right"))
        self.zoom.set(xlim=(pose[0] - self.half, pose[0] + self.half), ylim=(pose[1] - self.half, pose[1] + self.half))
        for trail, ref, patches in zip(self.trails, self.refs, self.vehicles, strict=True):
            trail.set_data(run.pose[:upto, 0], run.pose[:upto, 1])
            ref.set_xy(_arrow(pose_d, self.arrow_len))
            for patch, xy in zip(patches, corners, strict=True):
                patch.set_xy(xy)
        e_now = float(np.interp(tk, t, self.error_mm))
        self.err_line.set_data(t[:upto], self.error_mm[:upto])
        self.err_now.set_data([tk], [e_now])
        label = f"{run.title}   " if run.title else ""
        self.heading.set_text(f"{label}t = {tk - t[0]:5.2f} s   position error {e_now:6.2f} mm")
        canvas = self.fig.canvas
        canvas.restore_region(self.background)
        for artist in sorted(self.moving, key=lambda a: a.get_zorder()):  # stable: equal zorders keep their order
            self.fig.draw_artist(artist)
        rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[:, :, :3].copy())
        if self.palette is None:
            self.palette = _palette(rgb, _key_colours())
        return rgb.quantize(palette=self.palette, dither=Image.Dither.NONE)

    def overview_mapping(self) -> tuple[Callable[[np.ndarray], np.ndarray], tuple[int, int, int, int], tuple[int, int]]:
        """Odom [m] -> pixel (column, row) of the overview, its box [px] and the image size [px]."""
        width, height = self.fig.canvas.get_width_height()
        trans = self.ax.transData.frozen()
        bbox = self.ax.get_window_extent()

        def to_pixel(xy: np.ndarray) -> np.ndarray:
            disp = trans.transform(np.asarray(xy, dtype=float).reshape(-1, 2))
            return np.column_stack([disp[:, 0], height - disp[:, 1]])

        box = (int(bbox.x0), int(height - bbox.y1), int(bbox.x1), int(height - bbox.y0))
        return to_pixel, box, (int(width), int(height))

    def close(self) -> None:
        self.plt.close(self.fig)


def _palette(image: Any, colours: Sequence[str]) -> Any:
    """Make a palette image: ``image``'s colours by median cut, with each of ``colours`` kept exactly."""
    from matplotlib.colors import to_rgb  # noqa: PLC0415
    from PIL import Image  # noqa: PLC0415

    keys = np.array([[round(255 * c) for c in to_rgb(name)] for name in colours], dtype=np.uint8)
    # Bands of 8 rows of each key colour: big enough that median cut gives each its own entry.
    bands = np.repeat(keys[:, None, :], 8 * image.size[0], axis=1).reshape(-1, image.size[0], 3)
    sample = Image.fromarray(np.concatenate([np.asarray(image), bands], axis=0))
    return sample.quantize(colors=_PALETTE_COLOURS, method=Image.Quantize.MEDIANCUT)


def write_animation(
    run: RunArrays,
    path: str | Path,
    *,
    fps: float = 10.0,
    speedup: float | None = None,
    duration: float | None = None,
    dpi: float = 80.0,
    chase_half_width: float | None = None,
) -> AnimationInfo:
    """Write the animation of ``run`` to a GIF at ``path``.

    Parameters
    ----------
    run
        The series to show.
    path
        Output ``.gif`` file; its directory must exist.
    fps
        Frames per second of the file.
    speedup, duration
        Time scale (module docstring): run seconds per file second, or the file's length [s].
    dpi
        Pixels per inch of the 8 x 4.5 inch figure (80: 640 x 360 px).
    chase_half_width
        Half width [m] of the close-up (default: 1.5 x the chassis' larger extent).

    Raises
    ------
    AnimationError
        Bad timing options, fewer than 2 samples, or not a ``.gif`` path.
    """
    path = Path(path)
    if path.suffix.lower() != ".gif":
        msg = f"{path}: the animation is a GIF; give a path ending in .gif"
        raise AnimationError(msg)
    t = np.asarray(run.t, dtype=float)
    if t.size < 2:  # noqa: PLR2004 (interpolation needs two samples)
        msg = f"the run has {t.size} sample(s); an animation needs at least 2"
        raise AnimationError(msg)
    times = frame_times(t[0], t[-1], fps, speedup=speedup, duration=duration)
    n = run.params.n_casters
    pose = _interp(times, t, run.pose)
    pose_d = _interp(times, t, run.pose_d)
    alpha = _interp(times, t, run.alpha) if run.alpha is not None else np.repeat(pose[:, 2:3], n, axis=1)
    frames = _Frames(run, dpi=dpi, chase_half_width=chase_half_width)
    try:
        images = [frames.frame(tk, pose[k], pose_d[k], alpha[k]) for k, tk in enumerate(times)]
        to_pixel, box, size = frames.overview_mapping()
    finally:
        frames.close()
    # GIF delays are in centiseconds; a list keeps the average at 1 / fps where 100 / fps is not whole.
    edges = np.round(np.arange(len(images) + 1) * 100.0 / fps).astype(int) * 10
    images[0].save(path, save_all=True, append_images=images[1:], duration=list(np.diff(edges)), loop=0,
                   optimize=False, disposal=1)  # fmt: skip
    return AnimationInfo(path, times, float(fps), size, to_pixel, box)
