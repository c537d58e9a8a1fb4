"""Figures of a batched Monte Carlo robustness run. Each function returns `(fig, axes)`; the
caller saves or shows it. matplotlib is imported when a figure is drawn, never by `import jarc`.

Failed members (`ok` False) never contribute a metric value to a curve or a point's position:
they are counted, or marked apart.
"""

import math
from collections.abc import Mapping

import numpy as np

from .statistics import _draw_arrays, _finite_on_ok, _member_values, _ok_mask


def _failed_label(failures: int, n: int) -> str:
    return f"failed {failures}/{n} = {100.0 * failures / n:.3g}%"


def _controller_run(name: str, run, metric: str) -> tuple[np.ndarray, np.ndarray]:
    """The metric values and `ok` of one controller's entry of `plot_ecdf`'s `results`."""
    if not isinstance(run, Mapping) or "ok" not in run:
        raise ValueError(
            f"results[{name!r}] must be a mapping with an 'ok' array and the metric arrays "
            f"(directly or under 'metrics'), got {type(run).__name__}"
        )
    ok = _ok_mask(run["ok"])
    metrics = run["metrics"] if isinstance(run.get("metrics"), Mapping) else run
    if metric not in metrics:
        available = sorted(key for key in metrics if key not in ("ok", "metrics"))
        raise ValueError(f"results[{name!r}] has no metric {metric!r}; it has {available}")
    values = _member_values(f"results[{name!r}][{metric!r}]", metrics[metric], ok.shape[0])
    _finite_on_ok(f"results[{name!r}][{metric!r}]", values, ok)
    return values, ok


def plot_ecdf(results: Mapping[str, Mapping], metric: str, *, unit: str = ""):
    """Empirical CDF of one metric per controller, over each controller's ok members.

    **Arguments:**

    - `results`: controller name -> a mapping holding `ok` (boolean, shape (n,)) and the metric
        arrays (shape (n,)), either directly (`{**metrics, "ok": ok}`) or under `metrics`.
    - `metric`: the metric to draw.
    - `unit`: the metric's unit, for the axis label.

    **Returns:**

    `(fig, ax)`: one Axes. Each curve's legend entry gives the controller's failure fraction; a
    controller whose every member failed has an entry and no curve.
    """
    import matplotlib.pyplot as plt

    if not results:
        raise ValueError("results must hold at least one controller")
    runs = {name: _controller_run(name, run, metric) for name, run in results.items()}
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    for name, (values, ok) in runs.items():
        n, failures = ok.shape[0], int(np.count_nonzero(~ok))
        sample = np.sort(values[ok])
        label = f"{name} ({_failed_label(failures, n)})"
        if sample.size == 0:
            ax.plot([], [], label=label + ": no ok member")
            continue
        fraction = np.arange(1, sample.size + 1) / sample.size
        ax.step(sample, fraction, where="post", label=label)
    ax.set_xlabel(f"{metric} [{unit}]" if unit else metric)
    ax.set_ylabel("fraction of ok members <= value")
    ax.set_ylim(0.0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    return fig, ax


def plot_metric_vs_parameters(
    metric_values,
    ok,
    draws: Mapping[str, np.ndarray],
    metric_name: str,
    *,
    columns: int = 3,
):
    """One scatter panel per uncertain parameter: the metric of each ok member against the
    parameter's draw, and each failed member as a red x at the top edge of the panel (its metric
    is a frozen trajectory's value and is not drawn).

    **Arguments:**

    - `metric_values`: array of shape (n,), one value per member.
    - `ok`: boolean array of shape (n,), False where the member diverged.
    - `draws`: parameter name -> array of shape (n,), one panel each in this order.
    - `metric_name`: the y-axis label.
    - `columns`: panels per row, at most.

    **Returns:**

    `(fig, axes)`: a 1-D array of one Axes per parameter (unused grid cells removed).
    """
    import matplotlib.pyplot as plt

    ok = _ok_mask(ok)
    n = ok.shape[0]
    values = _member_values("metric_values", metric_values, n)
    _finite_on_ok("metric_values", values, ok)
    parameters = _draw_arrays(draws, n)
    if not parameters:
        raise ValueError("draws must hold at least one parameter")
    if isinstance(columns, bool) or not isinstance(columns, int) or columns < 1:
        raise ValueError(f"columns must be an integer >= 1, got {columns!r} panels")
    ncols = min(columns, len(parameters))
    nrows = math.ceil(len(parameters) / ncols)
    fig, grid = plt.subplots(
        nrows,
        ncols,
        figsize=(4.0 * ncols, 3.2 * nrows),
        squeeze=False,
        sharey=True,
        constrained_layout=True,
    )
    cells = grid.ravel()
    for cell in cells[len(parameters) :]:
        cell.remove()
    axes = cells[: len(parameters)]
    failures = int(np.count_nonzero(~ok))
    for ax, (name, p) in zip(axes, parameters.items()):
        ax.scatter(p[ok], values[ok], s=10, alpha=0.7, label=f"ok ({n - failures})")
        if failures:
            # x in data, y in axes coordinates: the marks sit at the top and leave the metric's
            # axis limits to the ok members
            ax.scatter(
                p[~ok],
                np.full(failures, 0.97),
                transform=ax.get_xaxis_transform(),
                marker="x",
                color="red",
                s=25,
                label=_failed_label(failures, n),
            )
        # autoscaling skips the blended marks: the x-range must hold every member's draw
        low, high = float(np.min(p)), float(np.max(p))
        pad = 0.05 * (high - low) or 0.05 * abs(low) or 0.5
        ax.set_xlim(low - pad, high + pad)
        ax.set_xlabel(name)
        ax.grid(alpha=0.3)
    for ax in axes[::ncols]:
        ax.set_ylabel(metric_name)
    axes[0].legend(loc="best", fontsize="small")
    return fig, axes


def plot_failure_map(
    ok,
    draws: Mapping[str, np.ndarray],
    x_name: str,
    y_name: str,
    *,
    bins: int | None = None,
):
    """The members on two uncertain parameters, ok and failed marked apart (pick the axes with
    `parameter_importance`).

    **Arguments:**

    - `ok`: boolean array of shape (n,), False where the member diverged.
    - `draws`: parameter name -> array of shape (n,).
    - `x_name`, `y_name`: the parameters on the two axes.
    - `bins`: with an integer >= 1, a background of the failure rate in a `bins` x `bins` grid
        over the drawn range (empty cells left blank) and its colorbar.

    **Returns:**

    `(fig, ax)`: the map's Axes (the colorbar, when drawn, is a second Axes of `fig`).
    """
    import matplotlib.pyplot as plt

    ok = _ok_mask(ok)
    n = ok.shape[0]
    for name in (x_name, y_name):
        if name not in draws:
            raise ValueError(f"draws has no parameter {name!r}; it has {sorted(draws)}")
    parameters = _draw_arrays({x_name: draws[x_name], y_name: draws[y_name]}, n)
    x, y = parameters[x_name], parameters[y_name]
    if bins is not None and (isinstance(bins, bool) or not isinstance(bins, int) or bins < 1):
        raise ValueError(f"bins must be None or an integer >= 1, got {bins!r} bins per axis")
    fig, ax = plt.subplots(figsize=(6.5, 5), constrained_layout=True)
    failures = int(np.count_nonzero(~ok))
    if bins is not None:
        all_counts, x_edges, y_edges = np.histogram2d(x, y, bins=bins)
        failed_counts, _, _ = np.histogram2d(x[~ok], y[~ok], bins=[x_edges, y_edges])
        rate = np.divide(
            failed_counts, all_counts, out=np.zeros_like(all_counts), where=all_counts > 0
        )
        mesh = ax.pcolormesh(
            x_edges,
            y_edges,
            np.ma.masked_where(all_counts == 0, rate).T,
            cmap="Reds",
            vmin=0.0,
            vmax=1.0,
            alpha=0.5,
        )
        fig.colorbar(mesh, ax=ax, label="failure rate in the cell")
    ax.scatter(x[ok], y[ok], s=10, marker="o", label=f"ok ({n - failures})")
    if failures:
        ax.scatter(x[~ok], y[~ok], s=30, marker="x", color="red", label=_failed_label(failures, n))
    ax.set_xlabel(x_name)
    ax.set_ylabel(y_name)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return fig, ax


__all__ = ["plot_ecdf", "plot_failure_map", "plot_metric_vs_parameters"]
