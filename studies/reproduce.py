"""``mfal reproduce``: every study, its tables beside the paper's, figures, one report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .plants import MACCEPA_ILQG_OPTIONS
from .report import plot_solution, write_report
from .runner import check_count, get_study, make_out_folder, run_study

__all__ = ["reproduce", "REPRODUCTION"]

# study -> trials (full, quick); a study whose module is absent is skipped with a note.
REPRODUCTION = {"lqr": (50, 3), "wrist": (50, 3), "sensors": (10, 1)}


def _solution_figures(out: Path) -> list[Path]:
    import models
    import ocp

    basis, w = ocp.hitting_basis(), [0.6, 0.02, 0.38]
    figs = []
    for name, plant, x0 in (("wrist", models.wrist(), [np.deg2rad(-20), 0.0]),
                            ("maccepa", models.maccepa(),
                             [np.deg2rad(-20), 0, np.deg2rad(-20), 0, 0, 0])):
        problem = ocp.OCP(plant, basis, w, x0, 0.02, 25)
        result = ocp.solve_ilqg(problem, **(MACCEPA_ILQG_OPTIONS if name == "maccepa" else {}))
        figs.append(plot_solution(problem, result, out / f"solve_{name}.png",
                                  title=f"{name}: hitting task, w = {w}, q0 = -20 deg"))
    return figs


def reproduce(out: str | Path = "results", quick: bool = False, jobs: int | None = None,
              seed: int = 0, scheduler: str | None = None) -> Path:
    """Run the studies (``quick``: few trials) and write ``out/report.md``."""
    out = Path(out)
    # checked before the folder exists: a bad argument leaves nothing behind
    seed = check_count("seed", seed, 0)
    if jobs is not None:
        jobs = check_count("jobs", jobs, 1)
    make_out_folder(out)
    sections = []
    for name, (full, few) in REPRODUCTION.items():
        try:
            spec = get_study(name)
        except (ImportError, AttributeError):
            sections.append((f"{name} study", "_not available in this version_", []))
            continue
        study_out = out / name
        run_study(spec, trials=few if quick else full, seed=seed, out=study_out, jobs=jobs,
                  scheduler=scheduler)
        figs = [study_out / f for f in json.loads((study_out / "figures.json").read_text())]
        sections.append((f"{name} study", (study_out / "table.md").read_text(), figs))
    sections.append(("Hitting task solved on both plants",
                     "A demonstration of the solvers, not a result: the hitting task of notes.md "
                     "(eps 0.01, Z 0.005) with fixed weights w = (0.6, 0.02, 0.38), from q0 = "
                     "-20 deg, solved by ILQG on each plant.", _solution_figures(out)))
    return write_report(out, sections)
