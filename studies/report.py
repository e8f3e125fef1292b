"""Figures and the Markdown report (matplotlib, PNG)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

if TYPE_CHECKING:  # annotations only
    from ocp import OCP, OCPResult

    from .learn import LearntWeights

__all__ = ["plot_solution", "plot_learning_curves", "plot_learnt", "write_report"]


def plot_solution(problem: OCP, result: OCPResult, path: str | Path,
                  title: str | None = None) -> Path:
    """State, control and feature panels of one OCP solution."""
    plant, basis = problem.plant, problem.basis
    t = np.arange(problem.horizon + 1) * problem.dt
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    ax = axes[0]
    for i, name in enumerate(plant.state_names[:2]):
        scale, unit = (180 / np.pi, "deg") if i == 0 else (1.0, "rad/s")
        side = ax if i == 0 else ax.twinx()
        side.plot(t, result.x[:, i] * scale, color=f"C{i}")
        side.set_ylabel(f"{name} [{unit}]", color=f"C{i}")  # each axis in its line's colour
        side.tick_params(axis="y", colors=f"C{i}")
    ax.set_xlabel("time [s]")
    ax.set_title("state")
    ax = axes[1]
    units = getattr(plant, "control_units", ("",) * plant.nu)
    for j, name in enumerate(plant.control_names):
        label = f"{name} [{units[j]}]" if units[j] else name
        ax.step(t[:-1], result.u[:, j], where="post", label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"control [{units[0]}]" if units[0] and len(set(units)) == 1 else "control")
    ax.set_title("control")
    ax.legend(fontsize=8)
    ax = axes[2]
    contrib = problem.weights * result.features
    bars = ax.bar(basis.names, contrib, color=["C2" if c <= 0 else "C3" for c in contrib])
    ax.bar_label(bars, fmt="%.3g", fontsize=8)  # a near-zero term still shows its value
    ax.axhline(0, color="k", lw=0.5)
    ax.set_ylabel("w_i xi_i")
    ax.set_title(f"cost terms (cost {result.cost:.4g})")
    status = f"{result.solver}: {result.message}"
    fig.suptitle(f"{title} ({status})" if title else f"{plant.name}, {status}")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_learning_curves(curves: dict[str, list[dict]], path: str | Path, title: str = "") -> Path:
    """``J_MWAL`` and weight error against MWAL iteration: median and spread per method.

    ``curves`` maps method -> list of per-trial dicts with ``J_MWAL`` and
    ``weight_error`` sequences (trials may stop at different iterations; a
    finished trial is held at its last value).
    """
    fig, axes = plt.subplots(2, 1, figsize=(8.5, 6), sharex=True)
    styles = ("-", "--", "-.", ":")
    for c, (method, trials) in enumerate(curves.items()):
        for ax, key in zip(axes, ("J_MWAL", "weight_error")):
            seqs = [np.asarray(tr[key], float) for tr in trials if tr.get(key)]
            if not seqs:
                continue
            L = max(len(s) for s in seqs)
            M = np.array([np.pad(s, (0, L - len(s)), mode="edge") for s in seqs])
            it = np.arange(1, L + 1)
            y = np.abs(M) if key == "J_MWAL" else M
            ax.plot(it, np.median(y, axis=0), color=f"C{c}", ls=styles[c % len(styles)],
                    lw=1.6, label=method)
            ax.fill_between(it, np.percentile(y, 10, axis=0), np.percentile(y, 90, axis=0),
                            color=f"C{c}", alpha=0.12)
    axes[0].set_ylabel("|J_MWAL| = |w.(v - ve)|")
    axes[1].set_ylabel("||w - w*||")
    for ax in axes:
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("MWAL iteration (the last point: the estimate returned)")
    axes[0].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    what = "median over trials, 10-90 % band; a finished trial is held at its last value"
    axes[0].set_title(f"{title}\n({what})" if title else f"learning curves ({what})",
                      fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_learnt(learnt: LearntWeights, path: str | Path, ranges: np.ndarray,
                plans: np.ndarray | None = None, dt: float | None = None,
                target_deg: float | None = None) -> Path:
    """``mfal learn --plot``: MWAL's weights and feature gaps per iteration, and MACCEPA's plans.

    Parameters
    ----------
    learnt : LearntWeights
    path : str or Path
        A figure file (the suffix picks the format).
    ranges : array (n,)
        The features' ranges, to show the gaps ``(v - ve) / range`` on one scale.
    plans : array (K, N + 1), optional
        MACCEPA's planned angles [deg] (:func:`studies.learn.maccepa_transfer`), with
        the control period ``dt`` [s] and the ball's angle ``target_deg``.
    """
    history, names = learnt.mwal.history, learnt.features
    rows = 3 if plans is not None else 2
    fig, axes = plt.subplots(rows, 1, figsize=(7.5, 2.6 * rows), squeeze=False)
    axes = axes[:, 0]
    it = np.arange(1, len(history["weights"]) + 1)
    for i, name in enumerate(names):
        axes[0].plot(it, history["weights"][:, i], color=f"C{i}", label=name)
        gap = (history["values"][:, i] - learnt.expert_values[i]) / ranges[i]
        axes[1].plot(it, gap, color=f"C{i}", label=name)
    axes[0].set_ylabel("weight")
    axes[0].set_title(f"learnt from {', '.join(learnt.channels)}: "
                      + ", ".join(f"{n} {w:.3f}" for n, w in zip(names, learnt.weights)),
                      fontsize=10)
    axes[1].axhline(0.0, color="0.5", lw=0.8)
    axes[1].set_ylabel("(v - ve) / range")
    axes[1].set_xlabel("MWAL iteration")
    for ax in axes[:2]:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if plans is not None:
        t = np.arange(plans.shape[1]) * dt
        for q in plans:
            axes[2].plot(t, q, color="C0", lw=1.2)
        if target_deg is not None:
            axes[2].axhline(target_deg, color="0.4", ls="--", lw=0.8, label="ball")
            axes[2].legend(fontsize=8)
        axes[2].set_xlabel("t [s]")
        axes[2].set_ylabel("MACCEPA angle [deg]")
        axes[2].grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(out: str | Path, sections: list[tuple[str, str, list]]) -> Path:
    """``out/report.md`` from (title, markdown table, figure paths) sections."""
    out = Path(out)
    lines = ["# Reproduction report", "",
             "Mori, Howard & Vijayakumar, *Model-Free Apprenticeship Learning for Transfer of "
             "Human Impedance Behaviour* (Humanoids 2011).", ""]
    for title, table_md, figures in sections:
        body = "\n".join("##" + ln if ln.startswith("# ") else ln
                         for ln in table_md.splitlines())  # H1 of a table -> H3
        lines += [f"## {title}", "", body, ""]
        for fig in figures:
            rel = Path(fig).resolve().relative_to(out.resolve())
            lines += [f"![{rel.stem}]({rel.as_posix()})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
