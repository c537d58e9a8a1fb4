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


#: A parameter with at most this many distinct drawn values (and fewer values than half its
#: members) is drawn on a categorical axis.
MAX_CATEGORIES = 12

#: Up to this many ok members are also drawn as points under the binned quantiles (above it a
#: cloud only hides the bands; the points are rasterised either way).
MAX_POINTS = 500

#: The bands of `plot_metric_vs_parameters`, as (low, high) quantiles.
_BANDS = ((0.05, 0.95), (0.25, 0.75))


def _levels(p: np.ndarray) -> np.ndarray | None:
    """The distinct values of a discrete parameter (sorted), or None for a continuous one."""
    levels = np.unique(p)
    if levels.size <= MAX_CATEGORIES and levels.size <= max(1, p.size // 2):
        return levels
    return None


def _category_names(name: str, levels: np.ndarray, categories) -> list[str]:
    """Tick labels of a discrete parameter's levels: `categories[name][value]` where given."""
    names = (categories or {}).get(name, {})
    labels = []
    for value in levels:
        match = [label for v, label in names.items() if np.isclose(float(v), value, rtol=1e-9)]
        labels.append(match[0] if match else format(float(value), ".4g"))
    return labels


def _check_bins(name: str, bins, allow_none: bool) -> None:
    if bins is None and allow_none:
        return
    if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
        expected = "None or an integer >= 1" if allow_none else "an integer >= 1"
        raise ValueError(f"{name} must be {expected}, got {bins!r} bins")


def _equal_count_edges(x: np.ndarray, bins: int) -> np.ndarray:
    """Bin edges holding about equal numbers of `x` (distinct, so every bin is non-empty)."""
    edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, bins + 1)))
    if edges.size < 2:
        edges = np.array([x.min() - 0.5, x.max() + 0.5])
    return edges


def _binned_quantiles(x: np.ndarray, y: np.ndarray, bins: int):
    """Per equal-count bin of `x`: the median `x`, and the median and band quantiles of `y`."""
    edges = _equal_count_edges(x, bins)
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
    centres, rows = [], []
    levels = [0.5] + [q for band in _BANDS for q in band]
    for b in range(edges.size - 1):
        inside = which == b
        if not np.any(inside):
            continue
        centres.append(np.median(x[inside]))
        rows.append(np.quantile(y[inside], levels))
    return np.asarray(centres), np.asarray(rows).reshape(-1, len(levels))


def plot_metric_vs_parameters(
    metric_values,
    ok,
    draws: Mapping[str, np.ndarray],
    metric_name: str,
    *,
    columns: int = 3,
    bins: int = 20,
    categories: Mapping[str, Mapping[float, str]] | None = None,
):
    """One panel per uncertain parameter: the metric's binned median over the ok members with
    its 25-75 % and 5-95 % bands, against the parameter's draw.

    A continuous parameter is cut into `bins` bins of equal member counts (the median, and the
    bands' quantiles, per bin, at the bin's median draw); with at most `MAX_POINTS` ok members
    the members are drawn too, as rasterised points. A discrete parameter (at most
    `MAX_CATEGORIES` distinct values, such as the ISO 8608 road class) gets a categorical axis:
    the median and the bands per value, labelled by `categories` (for example `{"road.roughness":
    {16e-6: "A", ...}}`) or by the value. Each failed member is a red x at the top edge of its
    panel (its metric is a frozen trajectory's value and is not drawn); on a categorical axis
    the tick label counts the failed members of its value.

    **Arguments:**

    - `metric_values`: array of shape (n,), one value per member.
    - `ok`: boolean array of shape (n,), False where the member diverged.
    - `draws`: parameter name -> array of shape (n,), one panel each in this order.
    - `metric_name`: the y-axis label.
    - `columns`: panels per row, at most.
    - `bins`: bins of a continuous parameter (an integer >= 1; fewer when the ok members are
      few: at least 10 members per bin).
    - `categories`: parameter name -> {drawn value: label} for discrete parameters.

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
    _check_bins("bins", bins, allow_none=False)
    ncols = min(columns, len(parameters))
    nrows = math.ceil(len(parameters) / ncols)
    # fixed margins, not a constrained layout: with 10 panels the layout engine's passes over
    # every tick label took most of the figure's time
    fig, grid = plt.subplots(
        nrows,
        ncols,
        figsize=(4.0 * ncols, 3.2 * nrows),
        squeeze=False,
        sharey=True,
        gridspec_kw={
            "left": 0.8 / (4.0 * ncols),
            "right": 0.98,
            "wspace": 0.08,
            "hspace": 0.45,
            "bottom": 0.55 / (3.2 * nrows),
            "top": 1.0 - 0.15 / (3.2 * nrows),
        },
    )
    cells = grid.ravel()
    for cell in cells[len(parameters) :]:
        cell.remove()
    axes = cells[: len(parameters)]
    failures = int(np.count_nonzero(~ok))
    n_ok = n - failures
    for ax, (name, p) in zip(axes, parameters.items()):
        levels = _levels(p)
        if levels is not None:
            _categorical_panel(ax, name, p, values, ok, levels, categories)
        else:
            _continuous_panel(ax, p, values, ok, max(1, min(bins, n_ok // 10)))
            if failures:
                # x in data, y in axes coordinates: the marks sit at the top and leave the
                # metric's axis limits to the ok members
                ax.scatter(
                    p[~ok],
                    np.full(failures, 0.97),
                    transform=ax.get_xaxis_transform(),
                    marker="x",
                    color="red",
                    s=25,
                    rasterized=True,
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
    handles, labels = [], []
    for ax in axes:  # one legend: every kind of mark once
        for handle, label in zip(*ax.get_legend_handles_labels()):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    axes[0].legend(handles, labels, loc="best", fontsize="small")
    return fig, axes


def _continuous_panel(ax, p, values, ok, bins) -> None:
    x, y = p[ok], values[ok]
    if x.size == 0:
        return
    if x.size <= MAX_POINTS:
        ax.scatter(x, y, s=6, alpha=0.35, color="0.4", rasterized=True, label="ok members")
    centres, rows = _binned_quantiles(x, y, bins)
    for (low, high), (i, j), alpha in zip(_BANDS, ((1, 2), (3, 4)), (0.2, 0.35)):
        ax.fill_between(
            centres,
            rows[:, i],
            rows[:, j],
            color="C0",
            alpha=alpha,
            lw=0,
            label=f"{100 * low:g}-{100 * high:g} %",
        )
    ax.plot(centres, rows[:, 0], color="C0", lw=1.6, marker=".", label="median of ok members")


def _categorical_panel(ax, name, p, values, ok, levels, categories) -> None:
    labels = _category_names(name, levels, categories)
    for k, value in enumerate(levels):
        here = np.isclose(p, value, rtol=1e-12, atol=0.0)
        y = values[here & ok]
        failed = int(np.count_nonzero(here & ~ok))
        if failed:
            labels[k] += f"\n({failed} failed)"
        if y.size == 0:
            continue
        q = np.quantile(y, [0.5, 0.05, 0.95, 0.25, 0.75])
        ax.vlines(k, q[1], q[2], color="C0", lw=1.5, alpha=0.5, label="5-95 %")
        ax.vlines(k, q[3], q[4], color="C0", lw=6, alpha=0.6, label="25-75 %")
        ax.plot([k], [q[0]], marker="_", ms=18, mew=2, color="k", label="median of ok members")
    ax.set_xticks(range(levels.size), labels)
    ax.set_xlim(-0.6, levels.size - 0.4)


def _map_axis(p: np.ndarray, bins: int):
    """One map axis: the members' coordinates, the cell edges and, for a discrete parameter,
    its levels (drawn at positions 0, 1, ..., one cell each)."""
    levels = _levels(p)
    if levels is None:
        return p, np.linspace(float(np.min(p)), float(np.max(p)), bins + 1), None
    position = np.searchsorted(levels, p).astype(float)
    return position, np.arange(levels.size + 1) - 0.5, levels


def _binned_median_2d(x, y, z, x_edges, y_edges):
    """The median of `z` in each cell of the grid (NaN where empty) and the cell counts."""
    ix = np.clip(np.searchsorted(x_edges, x, side="right") - 1, 0, x_edges.size - 2)
    iy = np.clip(np.searchsorted(y_edges, y, side="right") - 1, 0, y_edges.size - 2)
    median = np.full((x_edges.size - 1, y_edges.size - 1), np.nan)
    counts = np.zeros_like(median)
    cell = ix * (y_edges.size - 1) + iy
    order = np.argsort(cell, kind="stable")
    cells, starts = np.unique(cell[order], return_index=True)
    for c, group in zip(cells, np.split(z[order], starts[1:])):
        median.flat[c] = np.median(group)
        counts.flat[c] = group.size
    return median, counts


def plot_failure_map(
    ok,
    draws: Mapping[str, np.ndarray],
    x_name: str,
    y_name: str,
    *,
    bins: int | None = None,
    metric=None,
    metric_name: str = "metric",
    categories: Mapping[str, Mapping[float, str]] | None = None,
):
    """The members on two uncertain parameters, ok and failed marked apart (pick the axes with
    `parameter_importance`).

    With failures: the ok members as small rasterised points, the failed ones as red x, and
    with `bins` a background of the failure rate per cell. When no member failed and `metric`
    is given, the map says what the run does show instead: the median of `metric` over the
    members in each cell (`bins` x `bins`, default 16, fewer for few members), with its
    colorbar. A discrete parameter (the ISO 8608 road class) takes one cell per value, labelled
    by `categories` or by the value.

    **Arguments:**

    - `ok`: boolean array of shape (n,), False where the member diverged.
    - `draws`: parameter name -> array of shape (n,).
    - `x_name`, `y_name`: the parameters on the two axes.
    - `bins`: with an integer >= 1, the cells per continuous axis of the background (the failure
        rate; with no failure and `metric`, the metric's median).
    - `metric`: optional array of shape (n,), the metric coloured when nothing failed;
        `metric_name` its colorbar label.
    - `categories`: parameter name -> {drawn value: label} for discrete parameters.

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
    _check_bins("bins", bins, allow_none=True)
    failures = int(np.count_nonzero(~ok))
    fig, ax = plt.subplots(figsize=(6.5, 5), constrained_layout=True)
    if failures == 0 and metric is not None:
        values = _member_values("metric", metric, n)
        _finite_on_ok("metric", values, ok)
        cells = bins if bins is not None else int(np.clip(np.sqrt(n / 10.0), 2, 16))
        x, x_edges, x_levels = _map_axis(x, cells)
        y, y_edges, y_levels = _map_axis(y, cells)
        median, _ = _binned_median_2d(x[ok], y[ok], values[ok], x_edges, y_edges)
        mesh = ax.pcolormesh(
            x_edges, y_edges, np.ma.masked_invalid(median).T, cmap="viridis", shading="flat"
        )
        fig.colorbar(mesh, ax=ax, label=f"median {metric_name} in the cell")
        ax.set_title(f"no failure among {n} members", fontsize="medium")
    else:
        x, x_edges, x_levels = _map_axis(x, bins or 1)
        y, y_edges, y_levels = _map_axis(y, bins or 1)
        if bins is not None:
            all_counts, _, _ = np.histogram2d(x, y, bins=[x_edges, y_edges])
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
        dense = n - failures > MAX_POINTS
        # members of one discrete value spread over its cell (a fixed seed: the same figure
        # every time), so that they do not hide one another
        jitter = np.random.default_rng(0).uniform(-0.3, 0.3, (2, n))
        x = x + jitter[0] if x_levels is not None else x
        y = y + jitter[1] if y_levels is not None else y
        ax.scatter(
            x[ok],
            y[ok],
            s=3 if dense else 10,
            alpha=0.3 if dense else 1.0,
            marker="o",
            rasterized=True,
            label=f"ok ({n - failures})",
        )
        if failures:
            ax.scatter(
                x[~ok],
                y[~ok],
                s=30,
                marker="x",
                color="red",
                rasterized=True,
                label=_failed_label(failures, n),
            )
        ax.legend(loc="best", fontsize="small")
    if x_levels is not None:
        ax.set_xticks(range(x_levels.size), _category_names(x_name, x_levels, categories))
    if y_levels is not None:
        ax.set_yticks(range(y_levels.size), _category_names(y_name, y_levels, categories))
    ax.set_xlabel(x_name)
    ax.set_ylabel(y_name)
    ax.grid(alpha=0.3)
    return fig, ax


__all__ = ["plot_ecdf", "plot_failure_map", "plot_metric_vs_parameters"]
