"""The PNG report of one decision, like the paper's figures: what the camera saw with the human
grasp, the CoG and the candidates coloured by cost; the cost of each candidate; the robot's share
of the load against the share the cost aims for (the paper's Fig. 10); the chosen trajectory."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from loadshare_ros.core.frames import quat_to_matrix

# Kinect v1 depth intrinsics (the camera_depth_optical_frame of the recordings).
FX = FY = 525.0
CX, CY = 319.5, 239.5


def project(points: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates of (N, 3) points in the optical frame."""
    p = np.atleast_2d(points)
    return np.column_stack([FX * p[:, 0] / p[:, 2] + CX, FY * p[:, 1] / p[:, 2] + CY])


def write_report(snap: dict, path: Path, epsilon: float = 1.0) -> None:
    """Write the report of an Observer snapshot to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(13, 9.5))
    fig.suptitle("loadshare_ros: which grasp shares the load best, and why", fontsize=14)
    details = np.asarray(snap.get("ranked_details", np.zeros(0))).reshape(-1, 4)
    ranked_pos = snap["ranked_grasps"][0] if "ranked_grasps" in snap else np.zeros((0, 3))
    cmap = plt.get_cmap("RdYlGn_r")
    selected = snap.get("selected_grasp")
    sel_rank = _rank_of(selected[0], ranked_pos) if selected is not None else None
    _camera_view(fig, axes[0, 0], snap, ranked_pos, details, cmap)
    _costs(axes[0, 1], details, sel_rank, cmap)
    _robot_share(axes[1, 0], details, sel_rank, epsilon)
    _trajectory(axes[1, 1], snap)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _camera_view(fig, ax, snap: dict, ranked_pos: np.ndarray, details: np.ndarray, cmap) -> None:
    """What the camera saw: the object, the human grasp, the CoG, the candidates coloured by cost
    and the chosen grasp's axes, in pixels."""
    ax.set_title(
        "camera view: object, human grasp (pink), CoG (yellow),\n"
        "candidates by cost (green = cheap), chosen grasp (axes)"
    )
    if "object_cloud" in snap and len(snap["object_cloud"]):
        uv = project(snap["object_cloud"])
        ax.scatter(uv[:, 0], uv[:, 1], s=1, c="0.6", label="object (before the hand)")
    if len(ranked_pos):
        uv = project(ranked_pos)
        sc = ax.scatter(
            uv[:, 0],
            uv[:, 1],
            s=40,
            marker="s",
            c=details[:, 0],
            cmap=cmap,
            edgecolors="k",
            linewidths=0.3,
            label="candidates",
        )
        fig.colorbar(sc, ax=ax, label="cost (lower is better)")
    for key, colour, label in (
        ("human_grasp", "hotpink", "human grasp"),
        ("object_cog", "gold", "centre of gravity"),
    ):
        if key in snap:
            uv = project(snap[key])
            ax.scatter(uv[:, 0], uv[:, 1], s=180, c=colour, edgecolors="k", zorder=5, label=label)
    selected = snap.get("selected_grasp")
    if selected is not None:
        origin = project(selected[0])[0]
        for k, colour in enumerate("rgb"):
            tip = project(selected[0] + 0.1 * quat_to_matrix(selected[1])[:, k])[0]
            ax.annotate("", tip, origin, arrowprops=dict(color=colour, width=2, headwidth=7), zorder=6)
    ax.set_xlim(0, 640)
    ax.set_ylim(480, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.legend(loc="lower left", fontsize=8)


def _costs(ax, details: np.ndarray, sel_rank: int | None, cmap) -> None:
    """The cost of each ranked candidate, best first, the chosen one hatched."""
    ax.set_title("cost of each candidate (load-sharing QP), best first")
    if len(details):
        colours = cmap(_normalise(details[:, 0]))
        bars = ax.bar(np.arange(len(details)), details[:, 0], color=colours, edgecolor="k", linewidth=0.3)
        if sel_rank is not None:
            bars[sel_rank].set_hatch("//")
            bars[sel_rank].set_edgecolor("b")
            left = sel_rank < len(details) / 2  # the label grows away from the nearer edge
            ax.annotate(
                "chosen (best reachable)",
                (sel_rank, details[sel_rank, 0]),
                xytext=(-6 if left else 6, 18),
                textcoords="offset points",
                ha="left" if left else "right",
                color="b",
                arrowprops=dict(arrowstyle="->", color="b"),
            )
        ax.set_xlabel("rank")
    ax.set_ylabel("total cost  |f1|² + ω1²|τ1|² + ε²|f2|² + ε²ω2²|τ2|²")


def _robot_share(ax, details: np.ndarray, sel_rank: int | None, epsilon: float) -> None:
    """The robot's share of the load per candidate against the share the cost aims for (the
    paper's Fig. 10)."""
    target = 1.0 / (1.0 + epsilon**2)
    ax.set_title("robot's share of the load per candidate")
    if len(details):
        ax.plot(np.arange(len(details)), details[:, 1], "o-", color="tab:blue", label="robot share")
        if sel_rank is not None:
            ax.plot([sel_rank], [details[sel_rank, 1]], "o", ms=12, mfc="none", mec="b", label="chosen")
    ax.axhline(target, color="k", ls="--", label=f"aimed for: 1/(1+ε²) = {target:.0%} (ε = {epsilon:g})")
    ax.set_ylim(0, 1)
    ax.set_xlabel("rank")
    ax.set_ylabel("fraction of the weight the robot carries")
    ax.legend(fontsize=8)


def _trajectory(ax, snap: dict) -> None:
    """The chosen trajectory's joint positions, or why there is none."""
    ax.set_title("chosen trajectory: home → pre-grasp → grasp → close → lift")
    if "joint_trajectory" in snap:
        names, t, q = snap["joint_trajectory"]
        for j, name in enumerate(names):
            ax.plot(t, q[:, j], label=name)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("joint position [rad]")
        ax.legend(fontsize=7, ncol=2)
    else:
        ax.text(
            0.5,
            0.5,
            "no trajectory (arm_executor not running\nor nothing reachable)",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )


def _normalise(values: np.ndarray) -> np.ndarray:
    span = np.ptp(values)
    return (values - values.min()) / span if span > 0 else np.zeros_like(values)


def _rank_of(position: np.ndarray, ranked: np.ndarray) -> int | None:
    if not len(ranked):
        return None
    d = np.linalg.norm(ranked - position, axis=1)
    return int(np.argmin(d)) if d.min() < 1e-6 else None
