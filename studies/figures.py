"""Study figures: Fig. 3(d)/(e) planned trajectories, Table I as a plot."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .runner import load_trials  # noqa: E402

__all__ = ["plot_transfer", "plot_lqr_error_vs_samples", "wrist_figures", "lqr_figures",
           "sensor_figures"]

ORDER = ("exact", "mb_correct", "mb_incorrect", "mf", "mf_plan")


def plot_transfer(summary: dict, out: Path, plant: str, ball_deg: float) -> Path:
    """One column per method: angle trajectories with the hit region shaded (top),
    impact velocity as bars (middle), effort as circle areas (bottom)."""
    methods = [m for m in ORDER if m in summary["methods"]]
    methods += [m for m in summary["methods"] if m not in methods]
    trials = load_trials(out)
    s = summary["settings"]
    horizon = s["horizon"] if "horizon" in s else round(s["duration"] / s["dt"])
    t = np.arange(horizon + 1) * s["dt"]
    target = s["target_deg"]
    fig, axes = plt.subplots(3, len(methods), figsize=(3.2 * len(methods), 7.5),
                             gridspec_kw={"height_ratios": [3, 1.3, 1.3]}, squeeze=False)
    entries = summary["methods"]
    vmax = max(entries[m][f"impact_velocity_{plant}"]["mean"] for m in methods)
    emax = max(entries[m][f"effort_{plant}"]["mean"] for m in methods)
    starts = s["starts_deg"]
    for j, m in enumerate(methods):
        ax = axes[0, j]
        ax.axhspan(target - ball_deg, target + ball_deg, color="0.85",
                   label=f"accuracy cost's quadratic zone: {target:g} ± {ball_deg:.1f} deg")
        first = trials.get(m, [{}])[0].get("curves", {}).get("plans", {}).get(plant)
        if first is not None:
            for k, q in enumerate(np.asarray(first)):
                ax.plot(t, q, color=plt.cm.viridis(k / max(len(first) - 1, 1)), lw=1.4,
                        label=f"q0 = {starts[k]:g} deg" if k < len(starts) else None)
        ax.axvline(t[-1], color="k", lw=0.6, ls=":", label="T (impact)")
        err = entries[m][f"hit_error_{plant}"]["mean"]
        ax.set_title(f"{m}\nmean hit error {err:.2f} deg", fontsize=9)
        ax.set_xlabel("time [s]")
        if j == 0:
            ax.set_ylabel("joint angle [deg]")
        e = entries[m][f"impact_velocity_{plant}"]
        axes[1, j].bar([0], [e["mean"]], yerr=[e["std"]], color="C1", width=0.5)
        axes[1, j].set_xlim(-1, 1)
        axes[1, j].set_ylim(0, 1.15 * vmax)
        axes[1, j].set_xticks([])
        axes[1, j].set_ylabel("impact velocity [rad/s]" if j == 0 else "")
        eff = entries[m][f"effort_{plant}"]["mean"]
        ax3 = axes[2, j]
        ax3.scatter([0], [0], s=2500 * eff / emax, color="C4", alpha=0.5)
        ax3.text(0, 0, f"{eff:.3f}", ha="center", va="center", fontsize=9)
        ax3.set_xlim(-1, 1)
        ax3.set_ylim(-1, 1)
        ax3.axis("off")
        if j == 0:
            ax3.set_title("effort (circle area, relative to the largest here)", fontsize=9,
                          loc="left")
    lims = [a.get_ylim() for a in axes[0]]
    for a in axes[0]:
        a.set_ylim(min(lo for lo, _ in lims), max(hi for _, hi in lims))
    fig.suptitle(f"Plans under the learnt weights on the {plant} model "
                 f"(starts {starts} deg)\ntrajectories: first trial; "
                 "bars and circles: mean over trials")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 1))  # the legend below the panels hides no line
    path = out / f"transfer_{plant}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def wrist_figures(summary: dict, out: Path) -> list[Path]:
    """The wrist study's transfer figures (human and MACCEPA) in ``out``; their paths."""
    ball = np.rad2deg(summary["settings"]["eps"])
    return [plot_transfer(summary, Path(out), p, ball) for p in ("human", "maccepa")]


def sensor_figures(summary: dict, out: Path) -> list[Path]:
    """Fig. 4(d): MACCEPA's plans under each channel set's learnt weights."""
    ball = np.rad2deg(summary["settings"]["eps"])
    return [plot_transfer(summary, Path(out), "maccepa", ball)]


def plot_lqr_error_vs_samples(summary: dict, out: Path) -> Path | None:
    """Table I as a plot: weight and value error of the Laplacian basis against M (and of
    ``mf_plan_300``, planning with a Gaussian grid, at M = 300 when the study ran it)."""
    entries = {int(m.rsplit("_", 1)[1]): e for m, e in summary["methods"].items()
               if m.startswith("mf_laplacian_")}
    if not entries:
        return None
    Ms = sorted(entries)
    fig, axes = plt.subplots(1, 2, figsize=(9, 5))
    from .lqr import PAPER_TABLE  # here: the lqr module imports this one

    cells = [[[float(v) for v in PAPER_TABLE[f"mf_laplacian_{M}"][i].split(" ± ")]
              for M in (300, 600, 900)] for i in (0, 1)]  # (value, weight) x M x (mean, sd)
    paper = {k: [c[0] for c in cells[i]] for i, k in enumerate(("value_error", "weight_error"))}
    paper_sd = {k: [c[1] for c in cells[i]]
                for i, k in enumerate(("value_error", "weight_error"))}
    for ax, key in zip(axes, ("value_error", "weight_error")):
        mean = np.array([1e3 * entries[M][key]["mean"] for M in Ms])
        std = np.array([1e3 * entries[M][key]["std"] for M in Ms])
        lower = np.minimum(std, 0.9 * mean)           # log axis: keep bars positive
        ax.errorbar(Ms, mean, yerr=[lower, std], marker="o", capsize=4,
                    label="this toolkit: graph Laplacian (mf_laplacian_M)")
        p_mean, p_sd = np.array(paper[key]), np.array(paper_sd[key])
        ax.errorbar([300, 600, 900], p_mean, yerr=[np.minimum(p_sd, 0.9 * p_mean), p_sd],
                    fmt="s--", color="0.5", capsize=3,
                    label="paper (mean, s.d.; lower bars cut at 0.9 mean for the log axis)")
        plan = summary["methods"].get("mf_plan_300")
        if plan and plan.get(key, {}).get("mean") is not None:  # beyond the paper, M = 300
            ax.plot([300], [1e3 * plan[key]["mean"]], "*", color="C3", ms=11,
                    label=f"planning on the predicted paths (mf_plan_300) "
                          f"{1e3 * plan[key]['mean']:.1e}")
        refs = [f"{ref} {1e3 * summary['methods'][ref][key]['mean']:.1e}"
                for ref in ("mb_correct", "mf_poly") if ref in summary["methods"]]
        if refs:
            ax.plot([], [], " ", label="this toolkit: " + "; ".join(refs))
        ax.set_xlabel("auxiliary samples M")
        ax.set_ylabel(f"{key.replace('_', ' ')} x 1e-3")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2))  # below: the points
    fig.suptitle("LQR study: graph-Laplacian error against sample size (Table I)")
    fig.tight_layout()
    path = Path(out) / "lqr_error_vs_samples.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def lqr_figures(summary: dict, out: Path) -> list[Path]:
    """The LQR study's error-against-samples figure in ``out``, if any; its path."""
    path = plot_lqr_error_vs_samples(summary, out)
    return [path] if path else []
