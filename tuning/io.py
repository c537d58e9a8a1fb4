"""Files of tuning: tuned gains as JSON by dotted name (with the paper's values, the units and
the bounds, checked entry by entry when read back), and a comparison's files."""

import json
import pathlib

import numpy as np

from ._core import load_gains, save_gains
from .plots import plot_anytime, plot_loss


def save_comparison(out, comparison, *, metric: str, unit: str, extra: dict | None = None) -> list:
    """Write a `Comparison`'s files to the directory `out` (created when needed):

    - `gains.json`: the tuned gains with the paper's values, units and bounds (`save_gains`);
    - `history.jsonl`: one line per gradient step (`RunResult.history`);
    - `summary.json`: `extra` (the problem's own description) then `Comparison.to_json()`;
    - `samples.npz`: every member of every held-out set of every design
      (`baseline/...` for the paper's design, `<design>/<set>/...` beyond the main set);
    - `loss.png` (`plot_loss`), `anytime.png` (`plot_anytime` of the comparison's curves) and
      `heldout_ecdf.png` (the ECDF of `metric`, in `unit`, on the main held-out set,
      `jarc.plots.plot_ecdf`).

    **Returns:** the paths written.
    """
    import matplotlib.pyplot as plt

    from jarc.io import write_json
    from jarc.plots import plot_ecdf

    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result, problem = comparison.result, comparison.problem
    main = comparison.sets[0].name if comparison.sets else None
    written = [save_gains(out / "gains.json", result.gains, problem.space, problem.base_gains)]
    with open(out / "history.jsonl", "w") as f:
        for record in result.history:
            f.write(json.dumps(record) + "\n")
    written.append(out / "history.jsonl")
    written.append(write_json(out / "summary.json", {**(extra or {}), **comparison.to_json()}))
    np.savez(
        out / "samples.npz",
        **{
            f"{label if label != 'paper' else 'baseline'}{'' if name == main else '/' + name}/{k}": v
            for label, sets in comparison.runs.items()
            for name, run in sets.items()
            for k, v in run.samples().items()
        },
    )
    written.append(out / "samples.npz")
    fig, _ = plot_loss(result.history, result.start_val_loss, comparison.searches)
    fig.savefig(out / "loss.png", dpi=110)
    plt.close(fig)
    written.append(out / "loss.png")
    fig, _ = plot_anytime(comparison.anytime)
    fig.savefig(out / "anytime.png", dpi=110)
    plt.close(fig)
    written.append(out / "anytime.png")
    if comparison.sets:
        fig, _ = plot_ecdf(
            {
                f"{label} gains": {"ok": sets[main].ok, **sets[main].metrics}
                for label, sets in comparison.runs.items()
            },
            metric,
            unit=unit,
        )
        fig.savefig(out / "heldout_ecdf.png", dpi=110)
        plt.close(fig)
        written.append(out / "heldout_ecdf.png")
    return written


__all__ = ["load_gains", "save_comparison", "save_gains"]
