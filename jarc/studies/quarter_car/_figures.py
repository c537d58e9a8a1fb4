"""The figures of the quarter car study that `jarc.plots` does not draw: the Lyapunov rate
(Figs. 4-6), the indicator and epsilon of the adaptation (Figs. 13-14) and Fig. 16."""

import pathlib

import numpy as np

from jarc import ARCGains
from jarc.plots import plot_lyapunov_rate

from ._sampling import SamplingStudy


def _save(fig, path):
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)


def _plot_lyapunov(out: pathlib.Path):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5), constrained_layout=True)
    plot_lyapunov_rate(ARCGains(), ax=axes[0], title="Fig. 4: eps = 15000")
    close = {"e1_range": (-40.0, 40.0), "z2_range": (-0.02, 0.02)}
    plot_lyapunov_rate(ARCGains(), ax=axes[1], title="Fig. 5: 10 N (eps = 15000)", **close)
    plot_lyapunov_rate(
        ARCGains(eps11=60000.0, eps12=60000.0),
        ax=axes[2],
        title="Fig. 6: 20 N (eps = 60000)",
        **close,
    )
    _save(fig, out / "fig04_06_lyapunov.png")
    return "fig04_06_lyapunov.png"


def _plot_adaptation(rollout, out: pathlib.Path):
    import matplotlib.pyplot as plt

    t = np.asarray(rollout.ts)
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True, constrained_layout=True)
    axes[0].plot(t, np.asarray(rollout.signals["indicator"]), lw=0.8)
    axes[0].set_ylabel("Ind [N]")
    axes[0].set_title("Figs. 13-14: instability indicator and eps (eps adaptation)")
    axes[1].plot(t, np.asarray(rollout.signals["epsilon"]), lw=0.8)
    axes[1].set_ylabel("eps [N$^2$/s]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    _save(fig, out / "fig13_14_indicator_epsilon.png")


def plot_sampling_study(study: SamplingStudy):
    """Fig. 16 style: best force-error std against sampling frequency per controller.
    **Returns:** `(fig, ax)`."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    for kind in study.kinds:
        ax.plot(study.sample_rates, study.best_std[kind], "o-", label=kind)
    ax.set_xscale("log")
    ax.set_xlabel("sampling frequency [Hz]")
    ax.set_ylabel("best force-error std [N]")
    ax.set_title(
        f"Fig. 16: best of {study.num_candidates} designs, Ind < {study.indicator_limit} N"
    )
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    return fig, ax
