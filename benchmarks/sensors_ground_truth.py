"""Issue 8: ground truth for the sensor study's learner (simulation only).

For channels ``u1 + u2`` of simulated recordings, the study's model-free oracle is
fitted at the true weights ``w*``; its greedy policy is mapped back to muscle
activations through the inverse (noise-free) sensor matrix and rolled out on the true
wrist from the demonstrations' start states.  Reported per trial: the oracle's value
vector, the policy's true (rolled-out) features, the expert's (the demonstrations'
``ve``), and the angle and speed at the hit against the expert's DMS plans.

Run from the repository root: ``python benchmarks/sensors_ground_truth.py [trials]``.
Writes ``benchmarks/results/sensors_ground_truth.md``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))

from mfal import feature_expectations  # noqa: E402
from mfal.babbling import transitions_from_recordings  # noqa: E402
from mfal.preprocessing import demonstrations_from_recordings  # noqa: E402
from models import wrist  # noqa: E402
from ocp import OCP, solve_dms  # noqa: E402
from studies import sensors as S  # noqa: E402
from studies.learn import cost_basis  # noqa: E402
from studies.mf_setup import model_free_oracle  # noqa: E402

TRIALS = int(sys.argv[1]) if len(sys.argv) > 1 else 2
CHANNELS = ("u1", "u2")
GRIDS = {"6 x 6": 6, "10 x 5": [10, 5], "14 x 5 (default)": [14, 5]}


def trial(seed: int, settings: dict) -> dict:
    sensor = S._sensor(settings.get("sensor", {}))  # the study's, as its recordings use
    G = (np.asarray(sensor.mixing) * np.asarray(sensor.gains)[:, None])[:2]
    offset = np.asarray(sensor.offsets)[:2]
    basis, dt, T = cost_basis(settings), settings["dt"], settings["duration"]
    demo_recs, babbling = S._recordings(seed, S._key(settings))
    demos = demonstrations_from_recordings(demo_recs, CHANNELS, dt, T,
                                           np.deg2rad(settings["target_deg"]))
    data = transitions_from_recordings(babbling, CHANNELS, dt)
    sub = S._validated_subsample(seed, json.dumps(settings, sort_keys=True))
    train, test = sub.train_index, sub.test_index
    w = np.asarray(settings["true_weights"])
    orc = model_free_oracle(data.subset(train), basis, demos.start_states, demos.horizon,
                            settings["model_free"], np.random.default_rng(seed),
                            holdout=data.subset(test))
    v = orc(w)
    step = wrist().discretize(dt)
    x, xs, acts = demos.start_states.copy(), [demos.start_states.copy()], []
    for t in range(demos.horizon):
        a = np.clip(np.linalg.solve(G, (orc.action(t, x) - offset).T).T, 0.0, 1.0)
        x = np.array([np.asarray(step(xi, ai)).ravel() for xi, ai in zip(x, a)])
        xs.append(x)
        acts.append(a)
    X, A = np.stack(xs, 1), np.stack(acts, 1)
    expert = [solve_dms(OCP(wrist(), basis, w, x0, dt, demos.horizon))
              for x0 in demos.start_states]
    return {"v": v, "mc": basis.evaluate(X, A, dt).mean(0),
            "ve": feature_expectations(demos, basis),
            "hit": np.rad2deg(X[:, -1, 0]), "hit_expert": np.rad2deg([r.x[-1, 0] for r in expert]),
            "speed": X[:, -1, 1], "speed_expert": np.array([r.x[-1, 1] for r in expert])}


def main() -> None:
    lines = ["# Sensor study: the learner's greedy policy on the true wrist (issue 8)", "",
             f"Channels (u1, u2), the study's settings but for the state grid, oracle at w* = "
             f"{S.SETTINGS['true_weights']}; recording seeds 0..{TRIALS - 1} of the simulated "
             "recordings. Features (accuracy, velocity, effort): the oracle's v, the policy "
             "rolled out on the true wrist (MC), and the demonstrations' ve. Hit angle and speed "
             "at T over the 5 starts (target 18.4 deg).", "",
             "| state grid | trial | oracle v | policy MC | ve | hit [deg]: policy / expert "
             "| speed [rad/s]: policy / expert |", "|---|---|---|---|---|---|---|"]
    for label, points in GRIDS.items():
        settings = {**S.SETTINGS, "model_free": {**S.SETTINGS["model_free"], "points": points}}
        for seed in range(TRIALS):
            r = trial(seed, settings)
            fmt = lambda a: np.round(a, 3).tolist()  # noqa: E731
            lines.append(
                f"| {label} | {seed} | {fmt(r['v'])} | {fmt(r['mc'])} | {fmt(r['ve'])} "
                f"| {r['hit'].min():.1f}-{r['hit'].max():.1f} / "
                f"{r['hit_expert'].min():.1f}-{r['hit_expert'].max():.1f} "
                f"| {r['speed'].min():.1f}-{r['speed'].max():.1f} / "
                f"{r['speed_expert'].min():.1f}-{r['speed_expert'].max():.1f} |")
            print(lines[-1], flush=True)
    (ROOT / "results" / "sensors_ground_truth.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
