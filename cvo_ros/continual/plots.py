"""PNG plots of one run and of several runs side by side (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _none_to_nan(values) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def plot_run(results: dict, out_dir) -> list[Path]:
    """Average test loss; past / current / future; BWT, FR, FWT; prediction variability."""
    plt = _plt()
    out_dir = Path(out_dir)
    m = results["metrics"]
    label = f"{results.get('label', results['strategy'])} ({'action' if results.get('action') else 'no action'})"
    written = []
    k = np.arange(1, len(m["average_curve"]) + 1)

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(k, _none_to_nan(m["average_curve"]) * 1e3, marker="o", label="all apartments")
    ax.plot(k, _none_to_nan(m["seen_curve"]) * 1e3, marker=".", ls="--", label="seen apartments")
    ax.set(xlabel="experience", ylabel="average test loss (1e-3)", title=label)
    ax.legend()
    written.append(_save(fig, out_dir / "average_loss.png"))

    if results["strategy"] != "joint":
        fig, ax = plt.subplots(figsize=(6, 4))
        for key in ("past", "current", "future"):
            ax.plot(k, _none_to_nan(m[key]) * 1e3, marker="o", label=key)
        if any(v is not None for v in results.get("scratch_loss") or []):
            ax.plot(k, _none_to_nan(results["scratch_loss"]) * 1e3, ls=":", color="grey", label="scratch (current)")
        ax.set(xlabel="experience", ylabel="test loss (1e-3)", title=label)
        ax.legend()
        written.append(_save(fig, out_dir / "past_current_future.png"))

        fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
        for ax, key, scale, unit in zip(axes, ("bwt", "fr", "fwt"), (1e3, 100.0, 1e3), ("1e-3", "%", "1e-3")):
            ax.plot(k, _none_to_nan(m[key]) * scale, marker="o")
            ax.axhline(0.0, color="grey", lw=0.5)
            ax.set(xlabel="experience", ylabel=f"{key.upper()} ({unit})", title=key.upper())
        fig.suptitle(label)
        written.append(_save(fig, out_dir / "cl_metrics.png"))

    mae = results.get("component_mae") or {}
    if mae:
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
        for ax, comp, unit in zip(axes, ("dx", "dy", "dyaw"), ("m", "m", "rad")):
            rows = np.array(mae[comp], dtype=float)
            ax.plot(np.arange(1, len(rows) + 1), rows.mean(axis=1), marker="o", label="all apartments")
            if len(rows) == rows.shape[1]:
                ax.plot(k, np.diag(rows), marker=".", ls="--", label="current apartment")
            ax.set(xlabel="experience", ylabel=f"MAE ({unit})", title=comp)
        axes[0].legend()
        fig.suptitle(f"{label}: per-component mean absolute error")
        written.append(_save(fig, out_dir / "component_mae.png"))

    var = results.get("prediction_variability") or {}
    if var:
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
        names = list(var)
        x = np.arange(len(names))
        for i, (ax, comp) in enumerate(zip(axes, ("dx (m)", "dy (m)", "dyaw (rad)"))):
            # A diverged run's figures are None (NaN in the JSON): a gap, not a failed plot.
            def column(key, i=i):
                return _none_to_nan([var[n][key][i] for n in names])

            ax.errorbar(x - 0.1, column("true_mean"), yerr=column("true_2std"), fmt="o", capsize=4,
                        label="ground truth")
            ax.errorbar(x + 0.1, column("pred_mean"), yerr=column("pred_2std"), fmt="s", capsize=4,
                        label="prediction")
            ax.set_xticks(x, names)
            ax.set(title=comp)
        axes[0].legend()
        fig.suptitle(f"{label}: mean and 2 std per action, all test apartments, final model")
        written.append(_save(fig, out_dir / "prediction_variability.png"))
    return written


def plot_compare(runs, out_dir) -> list[Path]:
    """Average test loss per experience of every run, and final loss against training time."""
    plt = _plt()
    out_dir = Path(out_dir)
    written = []
    fig, axes = plt.subplots(1, 2, figsize=(12, 4), sharey=True)
    for ax, action in zip(axes, (False, True)):
        for r in runs:
            if bool(r.get("action")) != action:
                continue
            curve = _none_to_nan(r["metrics"]["average_curve"]) * 1e3
            if r["strategy"] == "joint":
                ax.axhline(curve[-1], ls="--", color="k", label=r.get("label", "joint"))
            else:
                ax.plot(np.arange(1, len(curve) + 1), curve, marker=".", label=r.get("label", r["strategy"]))
        ax.set(xlabel="experience", ylabel="average test loss (1e-3)", title="action" if action else "no action")
        ax.legend(fontsize=7)
    written.append(_save(fig, out_dir / "compare_average_loss.png"))

    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for ax, action in zip(axes, (False, True)):
        for r in runs:
            if r["strategy"] == "joint" or bool(r.get("action")) != action:
                continue
            t = np.cumsum(r["train_seconds"])
            curve = _none_to_nan(r["metrics"]["average_curve"]) * 1e3
            style = "-" if r["strategy"] in ("replay", "derpp") else ":"
            ax.plot(t, curve, style, marker=".", label=r.get("label", r["strategy"]))
        ax.set(xlabel="cumulative training time (s)", ylabel="average test loss (1e-3)",
               title=f"{'action' if action else 'no action'}: loss against training time (replay solid)")
        ax.legend(fontsize=7)
    written.append(_save(fig, out_dir / "loss_vs_time.png"))
    return written


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
