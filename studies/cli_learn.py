"""``mfal learn``: cost weights from a folder of recordings (:mod:`studies.learn`)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

__all__ = ["add_learn_parser", "cmd_learn"]


def _read_settings(path: str | None) -> dict:
    """A JSON object of settings overrides from ``path`` (none without a path)."""
    if path is None:
        return {}
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise ValueError(f"--settings: cannot read {path!r} ({err.strerror})") from None
    try:
        settings = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"--settings: {path!r} is not JSON ({err})") from None
    if not isinstance(settings, dict):
        raise ValueError(f"--settings: {path!r} must hold a JSON object of overrides, "
                         f"got {type(settings).__name__}")
    return settings


def _check_flags(args: argparse.Namespace) -> None:
    """Refuse flag values by the flag's name, before anything is read."""
    if not Path(args.recordings).is_dir():
        raise ValueError(f"recordings: {args.recordings!r} is not a folder")
    for flag, value in (("--duration", args.duration), ("--dt", args.dt),
                        ("--rate", args.rate)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise ValueError(f"{flag}: must be positive and finite, got {value:g}")
    if args.target_deg is not None and not np.isfinite(args.target_deg):
        raise ValueError(f"--target-deg: must be finite, got {args.target_deg:g}")
    if args.seed < 0:
        raise ValueError(f"--seed: must be a non-negative integer, got {args.seed}")
    if args.plot is not None:
        from .cli import _check_plot_path

        _check_plot_path(args.plot)
    if args.out is not None:
        out = Path(args.out)
        if out.is_dir():
            raise ValueError(f"--out: {args.out!r} is a folder; give a file name")
        if not out.resolve().parent.is_dir():
            raise ValueError(f"--out: folder {str(out.parent)!r} does not exist")


def _inputs(args: argparse.Namespace) -> tuple:
    """The recordings, channels and settings of ``mfal learn``, checked before learning."""
    from mfal.recordings import load_recordings, select_recordings

    from .learn import SETTINGS, check_settings
    from .settings import merge_settings

    _check_flags(args)
    settings = _read_settings(args.settings)
    for key in ("target_deg", "duration", "dt"):  # the flags win over the file
        if getattr(args, key) is not None:
            settings[key] = getattr(args, key)
    settings = merge_settings(SETTINGS, settings)
    check_settings(settings)
    channels = None
    if args.channels is not None:
        channels = [c.strip() for c in args.channels.split(",")]
        if not all(channels):
            raise ValueError(f"--channels: an empty channel name in {args.channels!r}")
        twice = sorted({c for c in channels if channels.count(c) > 1})
        if twice:
            raise ValueError(f"--channels: {', '.join(twice)} named more than once")
    recordings = load_recordings(args.recordings, expected_rate=args.rate)  # one read
    loaded = {}
    for kind in ("demonstration", "babbling"):
        if not select_recordings(recordings, kind):
            raise ValueError(f"recordings: {args.recordings!r} holds no {kind} trial "
                             f"(metadata kind={kind})")
        if channels is None:  # the first demonstration's, required of every file
            channels = list(select_recordings(recordings, kind)[0].channels)
        loaded[kind] = select_recordings(recordings, kind, channels, min_duration=(
            settings["duration"] if kind == "demonstration" else None))
    return loaded["demonstration"], loaded["babbling"], tuple(channels), settings


def _maccepa(learnt, settings: dict) -> tuple[dict, np.ndarray]:
    """MACCEPA's plans under the learnt weights from the demonstrations' start angles."""
    from models.maccepa import MaccepaParameters

    from .learn import maccepa_transfer

    starts = np.rad2deg(learnt.demonstrations.start_states[:, 0])
    limit = float(np.rad2deg(MaccepaParameters().u1_max))
    outside = [f"{q:.1f}" for q in starts if abs(q) > limit]
    if outside:  # its equilibrium servo starts at the joint angle
        raise ValueError(f"--maccepa: start angle(s) {', '.join(outside)} deg outside "
                         f"MACCEPA's servo range ±{limit:g} deg")
    transfer, angles = maccepa_transfer(settings, learnt.weights, starts, learnt.weights)
    print(f"MACCEPA ({settings['solver'].upper()} from the demonstrations' {len(starts)} start "
          f"angles): hit error {transfer['hit_error_maccepa']:.2f} deg, impact velocity "
          f"{transfer['impact_velocity_maccepa']:.2f} rad/s, effort "
          f"{transfer['effort_maccepa']:.3f}, plans converged "
          f"{bool(transfer['plans_converged_maccepa'])}")
    return transfer, angles


def cmd_learn(args: argparse.Namespace) -> int:
    """``mfal learn``: cost weights from a folder of recordings.

    Returns 0; 2 for a bad argument, file or setting (named on stderr); 1 when MWAL's
    oracle failed.  With ``--out`` the result is written even if the MACCEPA plans fail.
    """
    from .learn import learn_from_recordings

    try:
        demos, babbling, channels, settings = _inputs(args)
        learnt = learn_from_recordings(demos, babbling, channels, settings,
                                       np.random.default_rng(args.seed))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out, code = learnt.summary(), 1 if learnt.mwal.status == "oracle_failed" else 0
    r, sub = learnt.mwal, learnt.subsample
    print(f"learnt weights ({', '.join(learnt.features)}) from {', '.join(channels)}: "
          + " ".join(f"{w:.4f}" for w in learnt.weights))
    print(f"MWAL: {r.status}, {r.iterations} iterations ({r.message})")
    print(f"demonstrations: {len(demos)} trials, {len(learnt.labels)} start positions "
          f"({', '.join(learnt.labels)}); babbling: {len(babbling)} trials, "
          f"{learnt.transitions} transitions, {len(sub.train_index)} + {len(sub.test_index)} "
          f"subsampled after {sub.retries} retries (held-out TD error {sub.score:.3g}, "
          f"{'accepted' if sub.accepted else 'above the threshold: the best attempt'})")
    angles = None
    if args.maccepa:
        try:
            out["maccepa"], angles = _maccepa(learnt, settings)
        except ValueError as exc:  # e.g. a solver option; the weights stand
            print(f"error: {exc}", file=sys.stderr)
            code = 2
    if args.plot:
        from .learn import cost_basis
        from .report import plot_learnt

        try:
            figure = plot_learnt(learnt, args.plot, cost_basis(settings).scales, angles,
                                 settings["dt"], settings["target_deg"])
            print(f"plot: {figure}")
        except OSError as err:  # checked up front, but a folder may still refuse the file
            print(f"error: --plot: cannot write {args.plot!r} ({err})", file=sys.stderr)
            code = 2
    if args.out:
        out["settings"] = settings
        try:
            Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
        except OSError as err:  # checked up front, but a folder may still refuse the file
            print(f"error: --out: cannot write {args.out!r} ({err.strerror})", file=sys.stderr)
            return 2
        print(f"result: {args.out}")
    return code


def add_learn_parser(sub) -> None:
    """The ``learn`` subcommand's arguments, on ``mfal``'s subparsers."""
    s = sub.add_parser("learn", help="learn cost weights from a folder of recordings")
    s.add_argument("recordings", help="folder of .csv / .npz trials (docs/recordings.md)")
    s.add_argument("--channels", help="comma-separated EMG channels that form the control "
                                      "(default: the first demonstration's, which every "
                                      "file must then hold)")
    s.add_argument("--target-deg", type=float, dest="target_deg",
                   help="the ball's angle [deg] (default: 18.4, the paper's)")
    s.add_argument("--duration", type=float,
                   help="movement time before the impact [s] (default: 0.24)")
    s.add_argument("--dt", type=float, help="control period [s] (default: 0.02)")
    s.add_argument("--rate", type=float,
                   help="required sample rate [Hz] of every file (default: any)")
    s.add_argument("--settings", metavar="FILE.json",
                   help="overrides of studies.learn.SETTINGS, merged key by key")
    s.add_argument("--seed", type=int, default=0, help="(default: 0)")
    s.add_argument("--maccepa", action="store_true",
                   help="also plan MACCEPA under the learnt weights")
    s.add_argument("--out", metavar="FILE.json", help="write the result as JSON")
    s.add_argument("--plot", metavar="FILE.png",
                   help="save MWAL's weights and feature gaps per iteration (and with "
                        "--maccepa its planned angles)")
    s.set_defaults(func=cmd_learn)
