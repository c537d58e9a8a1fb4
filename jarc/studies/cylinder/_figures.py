"""The cylinder study's figures in the styles of the paper's Figs. 4-10, and the inter-event
histogram of the Zeno check. Each returns `(fig, axes)`."""

import numpy as np

from jarc import CylinderARCGains


def _save(fig, path):
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_tracking_errors(rollouts: dict, reference, title: str, switch_time=None):
    """Figs. 4/6 style: $z_1(t)$ (mm) of each named rollout. **Returns:** `(fig, ax)`."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True, constrained_layout=True)
    first = next(iter(rollouts.values()))
    t = np.asarray(first.ts)
    axes[0].plot(t, 1e3 * np.asarray(reference(first.ts)[0]), "k", lw=1.0, label="x_d")
    for name, r in rollouts.items():
        z1 = 1e3 * (np.asarray(r.states[:, 0]) - np.asarray(reference(r.ts)[0]))
        axes[1].plot(t, z1, lw=0.7, label=name)
        axes[0].plot(t, 1e3 * np.asarray(r.states[:, 0]), lw=0.7, label=name)
    axes[0].set_ylabel("position [mm]")
    axes[1].set_ylabel("z1 [mm]")
    axes[1].set_xlabel("time [s]")
    axes[0].set_title(title)
    for ax in axes:
        if switch_time is not None:
            ax.axvline(switch_time, color="grey", ls="--", lw=0.8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    return fig, axes


def plot_phase_metrics(c1_rows: dict, c2_rows: dict):
    """Fig. 5 style: per-phase L1, sqrt(int z1^2), max and transmissions of C1 and C2."""
    import matplotlib.pyplot as plt

    keys = [
        ("l1_mm_s", "||z1||_1 [mm s]"),
        ("l2_mm_s05", "sqrt(int z1^2) [mm s^0.5]"),
        ("max_mm", "max|z1| [mm]"),
        ("transmissions", "transmissions"),
        ("drops", "dropped packets"),
    ]
    fig, axes = plt.subplots(1, len(keys), figsize=(15, 3.6), constrained_layout=True)
    phases = list(c1_rows)
    x = np.arange(len(phases))
    for ax, (k, label) in zip(axes, keys):
        ax.bar(x - 0.2, [c1_rows[p][k] for p in phases], 0.4, label="C1")
        ax.bar(x + 0.2, [c2_rows[p][k] for p in phases], 0.4, label="C2")
        ax.set_xticks(x, phases)
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend()
    fig.suptitle("Fig. 5: Exp. 1 per-phase comparison (idle / congested)")
    return fig, axes


def plot_update_frequency(rollouts: dict, rate_cap: float, window: float = 1.0):
    """Fig. 7 style: sliding 1-s transmission rate and delivery rate, with the cap."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4), constrained_layout=True)
    for name, r in rollouts.items():
        dt = 1.0 / r.sample_rate
        n = max(1, int(round(window / dt)))
        for sig, style in (("transmit", "-"), ("delivered", ":")):
            flags = np.asarray(r.signals[sig], dtype=float)
            rate = np.convolve(flags, np.ones(n), mode="full")[: flags.size] / window
            ax.plot(np.asarray(r.ts), rate, style, lw=0.9, label=f"{name} {sig}")
    ax.axhline(rate_cap, color="k", ls="--", lw=0.8, label=f"cap {rate_cap:g} Hz")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("packets/s (sliding 1 s)")
    ax.set_title("Fig. 7: updating frequency in Exp. 2")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig, ax


def plot_control_inputs(rollouts: dict):
    """Fig. 8 style: the applied (held) valve command of each rollout, V."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        len(rollouts),
        1,
        figsize=(10, 2.2 * len(rollouts)),
        sharex=True,
        constrained_layout=True,
        squeeze=False,
    )
    for ax, (name, r) in zip(axes[:, 0], rollouts.items()):
        ax.plot(np.asarray(r.ts), np.asarray(r.commands[:, 0]), lw=0.6)
        ax.set_ylabel(f"{name}\nu [V]")
        ax.grid(alpha=0.3)
    axes[0, 0].set_title("Fig. 8: control inputs in Exp. 2 (actuator-held command)")
    axes[-1, 0].set_xlabel("time [s]")
    return fig, axes


def plot_etarc_signals(r):
    """Fig. 9 style: $\\xi$, $N(\\xi)$, $z_3$, trigger instants and inter-event times."""
    import matplotlib.pyplot as plt

    t = np.asarray(r.ts)
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True, constrained_layout=True)
    axes[0].plot(t, np.asarray(r.signals["xi"]), lw=0.8)
    axes[0].set_ylabel("xi")
    axes[1].plot(t, np.asarray(r.signals["nussbaum"]), lw=0.8)
    axes[1].set_ylabel("N(xi)")
    axes[2].plot(t, np.asarray(r.signals["z3"]), lw=0.6)
    axes[2].set_ylabel("z3 [N]")
    tr = np.asarray(r.signals["transmit"], dtype=bool)
    gaps = np.diff(t[tr])
    axes[3].plot(t[tr][1:], 1e3 * gaps, ".", ms=2)
    axes[3].set_ylabel("inter-event [ms]")
    axes[3].set_xlabel("time [s] (dots: trigger instants)")
    axes[0].set_title("Fig. 9: ET-ARC signals (Exp. 2, limited bandwidth)")
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig, axes


def plot_theta(rollouts: dict, gains: CylinderARCGains):
    """Fig. 10 style: the seven $\\hat\\theta_i$ with their bounds."""
    import matplotlib.pyplot as plt

    units = ["1/kg", "1/s", "m/s^2", "m/s^2", "Pa", "Pa m^3/s", "Pa m^3/s"]
    fig, axes = plt.subplots(4, 2, figsize=(11, 9), sharex=True, constrained_layout=True)
    for i, ax in enumerate(axes.flat[:7]):
        for name, r in rollouts.items():
            ax.plot(
                np.asarray(r.ts), np.asarray(r.signals[f"theta_hat_{i + 1}"]), lw=0.8, label=name
            )
        ax.axhline(float(gains.theta_min[i]), color="k", ls=":", lw=0.6)
        ax.axhline(float(gains.theta_max[i]), color="k", ls=":", lw=0.6)
        ax.set_ylabel(f"theta_{i + 1} [{units[i]}]", fontsize=8)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    axes.flat[7].axis("off")
    fig.suptitle("Fig. 10: parameter estimates in Exp. 2 (dotted: bounds)")
    return fig, axes


def plot_inter_event_histogram(coarse, fine):
    """Inter-event time histograms of ET-ARC at the 1 ms and the 0.1 ms check period."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    for name, r in (("1 ms check", coarse), ("0.1 ms check", fine)):
        t = np.asarray(r.ts)[np.asarray(r.signals["transmit"], dtype=bool)]
        gaps = 1e3 * np.diff(t)
        if gaps.size:
            ax.hist(gaps, bins=np.logspace(-1.5, 2.5, 80), histtype="step", label=name)
    ax.set_xscale("log")
    ax.set_xlabel("inter-event time [ms]")
    ax.set_ylabel("count")
    ax.set_title("ET-ARC inter-event times (Theorem 1: Zeno-free)")
    ax.legend()
    ax.grid(alpha=0.3)
    return fig, ax
