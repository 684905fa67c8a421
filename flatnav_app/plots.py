"""PNG figures (matplotlib, Agg backend): the plan of step 1 (paper Figs. 5-6)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flatnav.messages import Plan  # noqa: E402


def plot_plan(msg: Plan, out: Path, width: int = 320, height: int = 240) -> Path:
    """Desired vs virtual-robot image path, and x_d, y_d, psi_d over time."""
    img, rob, ref = msg.image_path, msg.robot_image_path, msg.reference
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    ax = axes[0, 0]
    ax.plot(img.u, img.v, "k-", lw=2, label="desired (eqs. 36, 39)")
    ax.plot(rob.u, rob.v, "b--", lw=1, label="virtual robot")
    ax.add_patch(plt.Rectangle((0, 0), width, height, fill=False, color="gray"))
    ax.set_xlim(-20, width + 20)
    ax.set_ylim(height + 20, -40)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title("image plane" + ("" if msg.feasible else " (INFEASIBLE)"))
    ax.legend(fontsize=8)
    t = np.array(ref.t, float)
    for ax, key, label in ((axes[0, 1], "x", "x_d [m]"), (axes[1, 0], "y", "y_d [m]")):
        ax.plot(t, np.array(getattr(ref, key), float), "k-")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    ax = axes[1, 1]
    ax.plot(t, np.degrees(np.array(ref.yaw, float)), "k-")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("psi_d [deg]")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
