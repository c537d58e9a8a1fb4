"""Monte Carlo statistics and figures: the Wilson interval against the textbook formula and
scipy, CVaR against hand computations, failed members kept out of every statistic, the worst
members, the parameter screening, the figures' axes, and the input errors."""

import json
import math
import subprocess
import sys

import matplotlib.pyplot as plt
import numpy as np
import pytest
import scipy.stats

import jarc


Z95 = 1.959963984540054  # the standard normal's 0.975 quantile


def _wilson_by_quadratic(k, n, z):
    # the interval's ends are the p with (p_hat - p)^2 = z^2 p (1 - p) / n: the two roots of
    # (1 + z^2/n) p^2 - (2 p_hat + z^2/n) p + p_hat^2 = 0
    p_hat = k / n
    a, b, c = 1 + z * z / n, -(2 * p_hat + z * z / n), p_hat * p_hat
    root = math.sqrt(b * b - 4 * a * c)
    return (-b - root) / (2 * a), (-b + root) / (2 * a)


@pytest.mark.parametrize("k, n", [(3, 20), (1, 7), (17, 50), (999, 1000), (50, 100)])
def test_wilson_interval_matches_the_textbook_formula_and_scipy(k, n):
    low, high = jarc.stats.wilson_interval(k, n)
    assert (low, high) == pytest.approx(_wilson_by_quadratic(k, n, Z95), rel=1e-12, abs=1e-15)
    reference = scipy.stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert (low, high) == pytest.approx((reference.low, reference.high), rel=1e-9, abs=1e-12)


def test_wilson_interval_other_confidence_matches_scipy():
    z99 = scipy.stats.norm.ppf(0.995)
    low, high = jarc.stats.wilson_interval(4, 40, confidence=0.99)
    assert (low, high) == pytest.approx(_wilson_by_quadratic(4, 40, z99), rel=1e-12)
    reference = scipy.stats.binomtest(4, 40).proportion_ci(confidence_level=0.99, method="wilson")
    assert (low, high) == pytest.approx((reference.low, reference.high), rel=1e-9)


def test_wilson_interval_zero_failures_is_an_upper_bound():
    low, high = jarc.stats.wilson_interval(0, 10)
    assert low == 0.0
    # z^2 / (n + z^2): 0.2775 for n = 10 at 95 %
    assert high == pytest.approx(Z95**2 / (10 + Z95**2), rel=1e-12)
    assert round(high, 4) == 0.2775
    low, high = jarc.stats.wilson_interval(10, 10)
    assert high == 1.0 and low == pytest.approx(1 - 0.2775, abs=1e-4)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(failures=0, n=0), "n"),
        (dict(failures=-1, n=10), "failures"),
        (dict(failures=11, n=10), "failures"),
        (dict(failures=2.5, n=10), "failures"),
        (dict(failures=True, n=10), "failures"),
        (dict(failures=1, n=10, confidence=1.0), "confidence"),
        (dict(failures=1, n=10, confidence=0.0), "confidence"),
        (dict(failures=1, n=10, confidence=95), "confidence"),
    ],
)
def test_wilson_interval_bad_input(kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field} must .* got .* (members|\(probability\))"):
        jarc.stats.wilson_interval(**kwargs)


def _cvar_by_minimisation(x, alpha):
    # Rockafellar-Uryasev: min over v of v + E[(x - v)^+] / (1 - alpha); the empirical objective
    # is piecewise linear with its kinks at the sample points
    return min(v + np.mean(np.maximum(x - v, 0.0)) / (1 - alpha) for v in x)


def test_cvar_hand_computations():
    x = np.array([7.0, 2.0, 10.0, 4.0, 1.0, 9.0, 3.0, 8.0, 5.0, 6.0])  # 1..10, shuffled
    assert jarc.stats.cvar(x, 0.8) == pytest.approx((10 + 9) / 2)  # a tail of two members
    assert jarc.stats.cvar(x, 0.75) == pytest.approx((10 + 9 + 0.5 * 8) / 2.5)  # 2.5 members
    assert jarc.stats.cvar(x, 0.9) == 10.0  # (1 - 0.9) * 10 is one member despite round-off
    assert jarc.stats.cvar(x, 0.5) == pytest.approx(8.0)
    assert jarc.stats.cvar(x, 0.01) == pytest.approx((54 + 0.9 * 1) / 9.9)  # 9.9 members


@pytest.mark.parametrize("alpha", [0.5, 0.63, 0.9, 0.95, 0.977])
def test_cvar_is_the_rockafellar_uryasev_minimum(alpha):
    x = np.random.default_rng(3).lognormal(size=137)
    assert jarc.stats.cvar(x, alpha) == pytest.approx(_cvar_by_minimisation(x, alpha), rel=1e-12)
    assert np.quantile(x, alpha) <= jarc.stats.cvar(x, alpha) <= x.max()


def test_cvar_bad_input():
    x = np.arange(9.0)
    with pytest.raises(ValueError, match="at least one member"):
        jarc.stats.cvar(x, 0.9)  # (1 - 0.9) * 9 = 0.9 members
    for alpha in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="alpha must lie in"):
            jarc.stats.cvar(x, alpha)
    with pytest.raises(ValueError, match="finite"):
        jarc.stats.cvar([1.0, np.nan, 2.0], 0.5)
    with pytest.raises(ValueError, match="1-D"):
        jarc.stats.cvar([], 0.5)


def _run(n=200, seed=0):
    rng = np.random.default_rng(seed)
    draws = {
        "plant.sprung_mass": rng.uniform(200.0, 400.0, n),
        "road.speed": rng.uniform(5.0, 30.0, n),
        "sensor.noise": rng.uniform(0.0, 1.0, n),
    }
    metrics = {
        "force_error_std": 10.0 + 0.1 * draws["plant.sprung_mass"] + rng.normal(0, 1.0, n),
        "body_acceleration_rms": rng.lognormal(0.0, 0.3, n),
    }
    ok = draws["road.speed"] < 26.0  # the fast members diverge
    failure_time = np.where(ok, np.inf, rng.uniform(0.1, 3.0, n))
    return metrics, ok, failure_time, draws


def _per_metric(summary):
    return {k: v for k, v in summary.items() if k.startswith(("force_", "body_"))}


@pytest.mark.parametrize("poison", [0.0, 1e9, -1e9, np.nan, np.inf])
def test_summarize_never_lets_a_failed_member_in(poison):
    metrics, ok, _, _ = _run()
    assert 0 < np.count_nonzero(~ok) < ok.size
    clean = {name: values[ok] for name, values in metrics.items()}
    reference = jarc.stats.summarize(clean, np.ones(ok.sum(), dtype=bool))
    poisoned = {name: np.where(ok, values, poison) for name, values in metrics.items()}
    summary = jarc.stats.summarize(poisoned, ok)
    assert _per_metric(summary) == _per_metric(reference)
    sample = metrics["force_error_std"][ok]
    assert summary["force_error_std_count"] == ok.sum() == summary["ok_count"]
    assert summary["force_error_std_mean"] == pytest.approx(sample.mean())
    assert summary["force_error_std_p50"] == pytest.approx(np.median(sample))
    assert summary["force_error_std_p90"] == pytest.approx(np.quantile(sample, 0.9))
    assert summary["force_error_std_p99"] == pytest.approx(np.quantile(sample, 0.99))
    assert summary["force_error_std_cvar90"] == pytest.approx(jarc.stats.cvar(sample, 0.9))
    assert summary["force_error_std_max"] == sample.max()
    assert summary["force_error_std_min"] == sample.min()
    assert summary["force_error_std_note"] is None
    failures = int(np.count_nonzero(~ok))
    assert summary["n"] == ok.size and summary["failures"] == failures
    assert summary["failure_fraction"] == failures / ok.size
    assert (summary["failure_ci_low"], summary["failure_ci_high"]) == jarc.stats.wilson_interval(
        failures, ok.size
    )
    assert summary["failure_upper_bound_only"] is False
    json.dumps(summary, allow_nan=False)


def test_summarize_zero_failures_reports_an_upper_bound():
    metrics, _, _, _ = _run(n=50)
    summary = jarc.stats.summarize(metrics, np.ones(50, dtype=bool))
    assert summary["failures"] == 0 and summary["failure_ci_low"] == 0.0
    assert summary["failure_upper_bound_only"] is True
    assert "upper bound" in summary["failure_note"]
    assert summary["failure_ci_high"] == pytest.approx(Z95**2 / (50 + Z95**2))


def test_summarize_every_member_failed_is_nan_free():
    metrics, _, _, _ = _run(n=20)
    metrics["force_error_std"][:5] = np.nan
    summary = jarc.stats.summarize(metrics, np.zeros(20, dtype=bool))
    assert summary["failures"] == 20 and summary["failure_fraction"] == 1.0
    assert summary["failure_ci_high"] == 1.0
    for stat in ("mean", "p50", "p90", "p99", "cvar90", "max", "min"):
        assert summary[f"force_error_std_{stat}"] is None
        assert summary[f"body_acceleration_rms_{stat}"] is None
    assert summary["force_error_std_count"] == 0
    assert "every one of the 20 members failed" in summary["force_error_std_note"]
    json.dumps(summary, allow_nan=False)


def test_summarize_levels_name_the_keys_and_a_small_sample_has_no_cvar():
    values = np.arange(1.0, 6.0)
    summary = jarc.stats.summarize(
        {"x": values}, np.ones(5, dtype=bool), quantiles=(0.25, 0.975), cvar_level=0.8
    )
    assert summary["x_p25"] == 2.0 and summary["x_p97.5"] == pytest.approx(4.9)
    assert summary["x_cvar80"] == 5.0
    small = jarc.stats.summarize({"x": values}, np.ones(5, dtype=bool))
    assert small["x_cvar90"] is None and "at least 10 ok members" in small["x_note"]
    assert small["x_mean"] == 3.0


def test_summarize_bad_input():
    metrics, ok, _, _ = _run(n=30)
    with pytest.raises(ValueError, match="ok must be a boolean"):
        jarc.stats.summarize(metrics, ok.astype(int))
    with pytest.raises(ValueError, match=r"metrics\['x'\] must hold one value per member"):
        jarc.stats.summarize({"x": np.zeros(29)}, ok)
    bad = np.where(ok, 1.0, 0.0)
    bad[np.flatnonzero(ok)[0]] = np.nan
    with pytest.raises(ValueError, match=r"metrics\['x'\] must be finite on the ok members"):
        jarc.stats.summarize({"x": bad}, ok)
    with pytest.raises(ValueError, match="quantiles must lie in"):
        jarc.stats.summarize(metrics, ok, quantiles=(50,))


def test_worst_members_order_and_draws():
    values = np.array([5.0, 1e9, 7.0, 0.0, 7.0, 2.0])
    ok = np.array([True, False, True, False, True, True])
    failure_time = np.array([np.inf, 2.5, np.inf, 0.5, np.inf, np.inf])
    draws = {"a": np.arange(6.0), "b": 10.0 * np.arange(6.0)}
    worst = jarc.stats.worst_members(values, ok, draws, k=4, failure_time=failure_time)
    assert [m["index"] for m in worst] == [3, 1, 2, 4]  # earliest failure first, ties by index
    assert [m["rank"] for m in worst] == [1, 2, 3, 4]
    assert worst[0] == {
        "rank": 1,
        "index": 3,
        "ok": False,
        "value": None,
        "failure_time": 0.5,
        "draws": {"a": 3.0, "b": 30.0},
    }
    assert worst[2]["value"] == 7.0 and worst[2]["failure_time"] is None
    ok_first = jarc.stats.worst_members(values, ok, draws, k=10, failures_first=False)
    assert [m["index"] for m in ok_first] == [2, 4, 0, 5, 1, 3]
    assert all(m["value"] is None for m in ok_first if not m["ok"])
    json.dumps(ok_first, allow_nan=False)
    with pytest.raises(ValueError, match="k must be an integer >= 1"):
        jarc.stats.worst_members(values, ok, draws, k=0)


def test_parameter_importance_ranks_the_driving_parameter_first():
    metrics, ok, _, draws = _run(n=400)
    ranking = jarc.stats.parameter_importance(metrics["force_error_std"], ok, draws)
    names = [name for name, _ in ranking]
    scores = dict(ranking)
    # the mass drives the metric, the speed drives the failures, the noise neither
    assert names[0] == "plant.sprung_mass" and names[-1] == "sensor.noise"
    assert scores["plant.sprung_mass"] > 0.9
    assert scores["road.speed"] > 4 * scores["sensor.noise"]
    assert all(isinstance(s, float) and 0.0 <= s <= 2.0 for s in scores.values())
    # a parameter that only drives the failures leads when the metric is noise
    noise = np.random.default_rng(9).normal(size=ok.size)
    assert jarc.stats.parameter_importance(noise, ok, draws)[0][0] == "road.speed"


def test_parameter_importance_constant_parameter_scores_zero():
    metrics, ok, _, draws = _run(n=50)
    draws = {**draws, "fixed": np.full(50, 3.0)}
    assert (
        dict(jarc.stats.parameter_importance(metrics["force_error_std"], ok, draws))["fixed"] == 0.0
    )


def test_plot_ecdf_one_curve_per_controller_from_the_ok_members():
    metrics, ok, _, _ = _run()
    poisoned = {name: np.where(ok, v, 1e9) for name, v in metrics.items()}
    results = {
        "LQ": {**poisoned, "ok": ok},
        "ARC": {"metrics": metrics, "ok": np.ones(ok.size, dtype=bool)},
        "broken": {**metrics, "ok": np.zeros(ok.size, dtype=bool)},
    }
    fig, ax = jarc.plots.plot_ecdf(results, "force_error_std", unit="N")
    assert fig.axes == [ax]
    lq = ax.lines[0]
    assert np.max(lq.get_xdata()) < 1e3  # the failed rows' 1e9 is not drawn
    np.testing.assert_array_equal(np.sort(lq.get_xdata()), np.sort(metrics["force_error_std"][ok]))
    labels = [text.get_text() for text in ax.get_legend().get_texts()]
    failures = int(np.count_nonzero(~ok))
    assert f"failed {failures}/{ok.size}" in labels[0]
    assert "failed 0/" in labels[1] and "no ok member" in labels[2]
    plt.close(fig)


def test_plot_metric_vs_parameters_one_panel_per_parameter():
    metrics, ok, _, draws = _run()
    draws = {**draws, "valve.gain": np.linspace(0.9, 1.1, ok.size)}
    values = np.where(ok, metrics["force_error_std"], 1e9)
    fig, axes = jarc.plots.plot_metric_vs_parameters(values, ok, draws, "force_error_std [N]")
    assert axes.shape == (4,) and len(fig.axes) == 4
    assert [ax.get_xlabel() for ax in axes] == list(draws)
    assert axes[0].get_ylim()[1] < 1e3  # the failed members sit on the edge, not at 1e9
    for ax, p in zip(axes, draws.values()):  # every member's draw inside its panel
        assert ax.get_xlim()[0] < p.min() and p.max() < ax.get_xlim()[1]
    # the binned median follows the metric's law in the sprung mass (10 + 0.1 m, noise sd 1):
    # a median of 10 or more members per bin lies within 1.5 N of it
    (median,) = [line for line in axes[0].lines if "median" in line.get_label()]
    x, y = np.asarray(median.get_xdata()), np.asarray(median.get_ydata())
    assert x.size == min(20, int(ok.sum()) // 10)  # 20 bins, at least 10 members each
    np.testing.assert_array_less(np.abs(y - (10.0 + 0.1 * x)), 1.5)
    labels = axes[0].get_legend_handles_labels()[1]
    assert {"5-95 %", "25-75 %", "median of ok members"} <= set(labels)
    assert any(label.startswith("failed ") for label in labels)
    plt.close(fig)


def test_plot_metric_vs_parameters_discrete_parameter_on_a_categorical_axis():
    rng = np.random.default_rng(3)
    n = 3000
    classes = jarc.signals.ISO8608_CLASSES
    roughness = rng.choice([classes[c] for c in "ABC"], n)
    speed = rng.uniform(10.0, 30.0, n)
    values = 40.0 * np.sqrt(roughness / classes["A"]) + rng.normal(0.0, 1.0, n)
    ok = speed < 29.0
    names = {"road.roughness": {v: c for c, v in classes.items()}}
    fig, axes = jarc.plots.plot_metric_vs_parameters(
        values, ok, {"road.roughness": roughness, "road.speed": speed}, "m", categories=names
    )
    ticks = [t.get_text() for t in axes[0].get_xticklabels()]
    failed = [int(np.count_nonzero((roughness == classes[c]) & ~ok)) for c in "ABC"]
    assert ticks == [f"{c}\n({k} failed)" for c, k in zip("ABC", failed)]
    # one median per class, each that class's median over its ok members
    medians = [line.get_ydata()[0] for line in axes[0].lines if "median" in line.get_label()]
    want = [np.median(values[(roughness == classes[c]) & ok]) for c in "ABC"]
    np.testing.assert_allclose(medians, want, rtol=1e-12)
    assert len(axes[1].collections) == 3  # the bands and the failure marks: no 3000-point cloud
    plt.close(fig)


def test_plot_failure_map_axes():
    _, ok, _, draws = _run()
    fig, ax = jarc.plots.plot_failure_map(ok, draws, "road.speed", "plant.sprung_mass")
    assert fig.axes == [ax] and ax.get_xlabel() == "road.speed"
    plt.close(fig)
    fig, ax = jarc.plots.plot_failure_map(ok, draws, "road.speed", "plant.sprung_mass", bins=6)
    assert len(fig.axes) == 2 and fig.axes[0] is ax  # the map and its colorbar
    plt.close(fig)
    with pytest.raises(ValueError, match="no parameter 'road.grade'"):
        jarc.plots.plot_failure_map(ok, draws, "road.grade", "road.speed")


def test_plot_failure_map_without_failures_colours_the_metric():
    metrics, _, _, draws = _run()
    ok = np.ones(200, dtype=bool)
    values = metrics["force_error_std"]
    fig, ax = jarc.plots.plot_failure_map(
        ok, draws, "plant.sprung_mass", "road.speed", bins=4, metric=values, metric_name="std"
    )
    assert len(fig.axes) == 2 and "no failure among 200 members" in ax.get_title()
    (mesh,) = ax.collections
    cells = np.asarray(mesh.get_array()).reshape(4, 4)  # rows: road.speed, columns: the mass
    x, y = draws["plant.sprung_mass"], draws["road.speed"]
    xi = np.minimum((4 * (x - x.min()) / (x.max() - x.min())).astype(int), 3)
    yi = np.minimum((4 * (y - y.min()) / (y.max() - y.min())).astype(int), 3)
    for i in range(4):
        for j in range(4):
            inside = (xi == j) & (yi == i)
            assert cells[i, j] == pytest.approx(np.median(values[inside]), rel=1e-12)
    plt.close(fig)


def test_import_jarc_does_not_import_matplotlib():
    code = (
        "import sys, json; import jarc; jarc.stats.summarize({'x': [1.0, 2.0]}, [True, True]); "
        "print(json.dumps('matplotlib' in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert json.loads(out.stdout.strip().splitlines()[-1]) is False


def test_cvar_tail_splits_whole_members_and_the_next_ones_weight():
    assert jarc.stats.cvar_tail(20, 0.9) == (2, 0.0)  # 0.1 * 20 in floats is 1.9999999999999996
    whole, fraction = jarc.stats.cvar_tail(10, 0.75)
    assert whole == 2 and fraction == pytest.approx(0.5)
    assert jarc.stats.cvar_tail(8, 0.75) == (2, 0.0)
    with pytest.raises(ValueError, match=r"tail \(1 - alpha\) \* n must hold at least one member"):
        jarc.stats.cvar_tail(5, 0.9)
    with pytest.raises(ValueError, match="alpha"):
        jarc.stats.cvar_tail(10, 1.0)
