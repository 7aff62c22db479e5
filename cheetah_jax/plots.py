"""Pictures of plans: trajectories, forces and a contact Gantt chart; a stick-figure GIF; solver bounds.

All functions write a file and return its path; they use matplotlib's non-interactive Agg backend.
"""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cheetah_jax.io import atomic_write_bytes  # noqa: E402
from cheetah_jax.plan import Plan  # noqa: E402
from cheetah_jax.program import FEET, contact_per_knot  # noqa: E402
from cheetah_jax.solvers.output import BoundSample  # noqa: E402

FOOT_COLORS = {"front": "tab:red", "hind": "tab:blue"}


def save_figure(fig, path: str | Path, **kwargs) -> Path:
    """Write ``fig`` atomically (format from the suffix, tight bounding box) and close it."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format=Path(path).suffix.lstrip(".") or "png", bbox_inches="tight", **kwargs)
    plt.close(fig)
    return atomic_write_bytes(path, buffer.getvalue())


def contact_segments(times: np.ndarray, contact: np.ndarray) -> list[tuple[float, float]]:
    """(start, length) of every stance interval of one foot; interval k is in stance when knot k is."""
    segments, start = [], None
    for k in range(len(times) - 1):
        if contact[k] > 0.5 and start is None:
            start = times[k]
        if contact[k] <= 0.5 and start is not None:
            segments.append((start, times[k] - start))
            start = None
    if start is not None:
        segments.append((start, times[-1] - start))
    return segments


def _plan_arrays(plan: Plan):
    problem = plan.problem()
    v = plan.variables
    return problem, v, plan.knot_times(), contact_per_knot(problem, np.asarray(v.contact))


def draw_gantt(ax, times, contact, label_prefix=""):
    for row, foot in enumerate(FEET):
        ax.broken_barh(contact_segments(times, contact[:, row]), (row - 0.35, 0.7), color=FOOT_COLORS[foot],
                       alpha=0.8)
    ax.set_yticks(range(len(FEET)), [f"{label_prefix}{foot}" for foot in FEET])
    ax.set_ylim(-0.6, len(FEET) - 0.4)


def plot_plan(plan: Plan, path: str | Path, title: str | None = None) -> Path:
    """A side view of the plan on its terrain (:func:`draw_side_view`), then over time: the body, the feet, the
    ground forces and the stance chart."""
    problem, v, t, contact = _plan_arrays(plan)
    fig, (side, *axes) = plt.subplots(5, 1, figsize=(8, 11.5), gridspec_kw={"height_ratios": [2.2, 2, 2, 2, 1]})
    for ax in axes[1:]:
        ax.sharex(axes[0])
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    fig.subplots_adjust(hspace=0.3, top=0.94)
    draw_side_view(side, problem, v, contact)
    ax = axes[0]
    ax.plot(t, v.body[:, 0], label="x (m)")
    ax.plot(t, v.body[:, 1], label="y (m)")
    ax.plot(t, v.body[:, 2], label="pitch (rad, nose up +)")
    ax.plot(t, v.body[:, 3], "--", label="vx (m/s)")
    ax.set_ylabel("body")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    ax = axes[1]
    for i, foot in enumerate(FEET):
        clearance = v.foot_pos[:, i, 1] - problem.terrain.height(v.foot_pos[:, i, 0], np)
        ax.plot(t, clearance, color=FOOT_COLORS[foot], label=f"{foot} height above ground")
        ax.plot(t, v.foot_pos[:, i, 0] - v.body[:, 0], ":", color=FOOT_COLORS[foot], label=f"{foot} x - body x")
    ax.set_ylabel("feet (m)")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    ax = axes[2]
    weight = problem.body_weight
    for i, foot in enumerate(FEET):
        ax.plot(t, v.force[:, i, 1] / weight, color=FOOT_COLORS[foot], label=f"{foot} Fy")
        ax.plot(t, v.force[:, i, 0] / weight, "--", color=FOOT_COLORS[foot], label=f"{foot} Fx")
    ax.set_ylabel("force (body weights)")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    draw_gantt(axes[3], t, contact)
    axes[3].set_xlabel("time (s)")
    axes[3].set_title("stance", fontsize=9)
    for boundary in np.cumsum(v.durations)[:-1]:
        for ax in axes:
            ax.axvline(boundary, color="0.7", lw=0.8, zorder=0)
    cost = "-" if plan.objective is None else f"{plan.objective:.4g}"
    fig.suptitle(title or f"{plan.solver.name}: {plan.status}, cost {cost}")
    return save_figure(fig, path, dpi=110)


def stick_figure(problem, body_state, feet) -> tuple[np.ndarray, list[np.ndarray]]:
    """World coordinates of the torso (hind hip -> front hip) and of each leg (hip -> foot)."""
    x, y, theta = body_state[:3]
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    hips = np.asarray(problem.hip) @ rot.T + [x, y]
    torso = np.array([hips[1], hips[0]])
    legs = [np.array([hips[i], feet[i]]) for i in range(2)]
    return torso, legs


def draw_terrain(ax, terrain, xs) -> None:
    """The ground under ``xs``: filled where a foot can stand (every region of stepping stones, gaps left open
    with the riser a swinging foot stays above drawn dashed)."""
    regions = getattr(terrain, "regions", None)
    if regions is None:
        ax.fill_between(xs, terrain.height(xs, np), -0.2, color="0.85")
        return
    for start, end, height in regions:
        left, right = max(start, xs[0]), min(end, xs[-1])
        if left < right:
            ax.fill_between([left, right], [height, height], -0.2, color="0.75")
    ax.plot(xs, terrain.height(xs, np), "--", color="0.5", lw=0.8)


def draw_side_view(ax, problem, v, contact) -> None:
    """The terrain (:func:`draw_terrain`: stones and gaps), the path of the CoM and of each foot, each stance
    foothold as a filled dot, and the stick figure at the start, at every phase boundary and at the end."""
    x_min, x_max = float(v.foot_pos[:, :, 0].min()) - 0.2, float(v.foot_pos[:, :, 0].max()) + 0.2
    draw_terrain(ax, problem.terrain, np.linspace(x_min, x_max, 400))
    for k in np.unique(np.r_[0, np.arange(1, problem.n_phases) * problem.knots_per_phase, problem.n_knots - 1]):
        torso, legs = stick_figure(problem, v.body[k], v.foot_pos[k])
        ax.plot(*torso.T, color="0.3", lw=2, alpha=0.5)
        for i, foot in enumerate(FEET):
            ax.plot(*legs[i].T, color=FOOT_COLORS[foot], lw=1, alpha=0.5)
    ax.plot(v.body[:, 0], v.body[:, 1], color="k", lw=1, label="CoM")
    for i, foot in enumerate(FEET):
        stance = contact[:, i] > 0.5
        ax.plot(v.foot_pos[:, i, 0], v.foot_pos[:, i, 1], ":", color=FOOT_COLORS[foot], lw=1)
        ax.plot(v.foot_pos[stance, i, 0], v.foot_pos[stance, i, 1], "o", color=FOOT_COLORS[foot], ms=5,
                label=f"{foot} foot in stance")
    ax.set_xlim(x_min, x_max)
    ax.set_ylim(-0.2, float(v.body[:, 1].max()) + 0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("side view (m)")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)


def animate_plan(plan: Plan, path: str | Path, fps: int = 12, repeats: int = 1) -> Path:
    """A stick-figure GIF of the plan on its terrain (periodic plans can be shown ``repeats`` times)."""
    from PIL import Image

    problem, v, t, contact = _plan_arrays(plan)
    shift = float(problem.travel) if problem.task_kind == "periodic" else 0.0
    x_min = float(v.foot_pos[:, :, 0].min()) - 0.3
    x_max = float(v.foot_pos[:, :, 0].max()) + 0.3 + shift * (repeats - 1)
    ground_x = np.linspace(x_min, x_max, 400)
    frames = []
    scale = 0.3 / problem.body_weight
    for cycle in range(repeats):
        for k in range(problem.n_knots - (1 if cycle < repeats - 1 else 0)):
            offset = np.array([cycle * shift, 0.0])
            body = v.body[k].copy()
            body[:2] += offset
            feet = v.foot_pos[k] + offset
            torso, legs = stick_figure(problem, body, feet)
            fig, ax = plt.subplots(figsize=(6, 2.8))
            draw_terrain(ax, problem.terrain, ground_x)
            ax.plot(*torso.T, color="k", lw=4)
            ax.plot(*body[:2], "o", color="k")
            for i, foot in enumerate(FEET):
                stance = contact[k, i] > 0.5
                ax.plot(*legs[i].T, color=FOOT_COLORS[foot], lw=2.5)
                ax.plot(*feet[i], "o" if stance else "s", color=FOOT_COLORS[foot], ms=6,
                        mfc=FOOT_COLORS[foot] if stance else "white")
                ax.arrow(*feet[i], *(v.force[k, i] * scale), color="tab:green", width=0.004,
                         length_includes_head=True)
            ax.set_xlim(x_min, x_max)
            ax.set_ylim(-0.2, float(v.body[:, 1].max()) + 0.4)
            ax.set_aspect("equal")
            ax.set_title(f"t = {t[k] + cycle * problem.duration:.2f} s   (green: ground force, filled foot: stance)",
                         fontsize=8)
            buffer = io.BytesIO()
            fig.savefig(buffer, format="png", dpi=80)
            plt.close(fig)
            frames.append(Image.open(io.BytesIO(buffer.getvalue())).convert("P", palette=Image.ADAPTIVE))
    out = io.BytesIO()
    frames[0].save(out, format="GIF", save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    return atomic_write_bytes(path, out.getvalue())


@dataclasses.dataclass(frozen=True)
class BoundsPanel:
    """One panel of :func:`plot_bounds`: the bound histories of one task's searches, by solver label, and plans
    (label, time s, cost) to mark."""

    title: str
    histories: tuple[tuple[str, tuple[BoundSample, ...]], ...]
    marks: tuple[tuple[str, float | None, float | None], ...] = ()

    def series(self, label: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Time, primal and dual bound of ``label``'s search as float arrays (NaN where a bound is not known)."""
        history = dict(self.histories)[label]

        def floats(values):
            return np.array([np.nan if x is None else x for x in values], dtype=float)

        return (floats(s.time_s for s in history), floats(s.primal for s in history),
                floats(s.dual for s in history))


def plot_bounds(panels: Sequence[BoundsPanel], path: str | Path) -> Path:
    """Primal and dual bounds over time (steps, each sample a dot), one panel per task, relaxed plans starred."""
    cols = min(3, max(1, len(panels)))
    rows = int(np.ceil(len(panels) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.6 * rows), squeeze=False)
    styles, markers = ["-", "--", ":", "-."], ["o", "s", "^", "D"]  # a solver's line and marker, told apart
    for ax, panel in zip(axes.ravel(), panels):
        for j, (label, _) in enumerate(panel.histories):
            time_s, primal, dual = panel.series(label)
            for values, color, what in ((primal, "tab:red", "primal"), (dual, "tab:blue", "dual")):
                ax.step(time_s, values, styles[j % len(styles)], where="post", color=color,
                        marker=markers[j % len(markers)], ms=4 - j % len(markers) * 0.5, label=f"{label} {what}")
        for label, mark_time, cost in panel.marks:
            if cost is not None and mark_time is not None:
                ax.plot(mark_time, cost, "*", ms=12, label=f"{label} ({mark_time:.2g} s)")
        ax.set_xscale("symlog", linthresh=0.1)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("cost")
        ax.set_title(panel.title, fontsize=10)
        ax.legend(fontsize=7)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def plot_overlay(plans: Sequence[Plan], labels: Sequence[str], path: str | Path) -> Path:
    """Two (or more) plans on the same axes: body, foot heights, vertical forces and contact schedules."""
    fig, axes = plt.subplots(3 + len(plans), 1, figsize=(8, 7 + 0.9 * len(plans)), sharex=True,
                             gridspec_kw={"height_ratios": [2, 2, 2] + [1] * len(plans)})
    styles = ["-", "--", ":", "-."]
    for j, (plan, label) in enumerate(zip(plans, labels)):
        problem, v, t, contact = _plan_arrays(plan)
        style = styles[j % len(styles)]
        axes[0].plot(t, v.body[:, 1], style, color="tab:green", label=f"{label} y")
        axes[0].plot(t, v.body[:, 2], style, color="tab:purple", label=f"{label} pitch")
        for i, foot in enumerate(FEET):
            axes[1].plot(t, v.foot_pos[:, i, 1], style, color=FOOT_COLORS[foot], label=f"{label} {foot}")
            axes[2].plot(t, v.force[:, i, 1] / problem.body_weight, style, color=FOOT_COLORS[foot],
                         label=f"{label} {foot}")
        draw_gantt(axes[3 + j], t, contact)
        axes[3 + j].set_title(f"stance: {label}", fontsize=9)
    axes[0].set_ylabel("body y (m), pitch (rad)")
    axes[1].set_ylabel("foot y (m)")
    axes[2].set_ylabel("Fy (body weights)")
    for ax in axes[:3]:
        ax.legend(fontsize=7, ncol=2)
    axes[-1].set_xlabel("time (s)")
    return save_figure(fig, path, dpi=110)
