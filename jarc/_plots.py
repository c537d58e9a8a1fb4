"""Figures. Each function returns `(fig, axes)`; the caller saves or shows it. matplotlib is
imported when a figure is drawn, never by `import jarc`."""

import numpy as np

from ._engine.engine import Rollout
from ._metrics import filtered_force_demand, force_error, instability_indicator


def plot_force_tracking(rollout: Rollout, title: str = "Force tracking"):
    """Seed 1 Figs. 7-10 style: $F_a$ against $F_d'$, the error $e_1$, the valve current and
    the instability indicator."""
    import matplotlib.pyplot as plt

    t = np.asarray(rollout.ts)
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True, constrained_layout=True)
    axes[0].plot(t, np.asarray(filtered_force_demand(rollout)), label="$F_d'$ (desired, filtered)")
    axes[0].plot(t, np.asarray(rollout.states[:, 4]), label="$F_a$ (actual)", lw=0.8)
    axes[0].set_ylabel("force [N]")
    axes[0].legend(loc="upper right")
    axes[0].set_title(title)
    axes[1].plot(t, np.asarray(force_error(rollout)), lw=0.8)
    axes[1].set_ylabel("$e_1 = F_a - F_d'$ [N]")
    axes[2].plot(t, 1e3 * np.asarray(rollout.commands[:, 0]), lw=0.8)
    axes[2].set_ylabel("$i_{sv}$ [mA]")
    axes[3].plot(t, np.asarray(instability_indicator(rollout)), lw=0.8)
    axes[3].axhline(2.5, color="k", ls=":", lw=0.8)
    axes[3].set_ylabel("Ind [N]")
    axes[3].set_xlabel("time [s]")
    if not bool(rollout.ok):
        for ax in axes:
            ax.axvline(float(rollout.failure_time), color="r", ls="--", lw=0.8)
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig, axes
