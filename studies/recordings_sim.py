"""Simulated recordings of the paper's experiment (Section IV-B), written as real files.

No human data ships with the project, so the wrist model (eqs. 14-16) plays the
demonstrator: for each start position it solves the hitting OCP (eq. 17) under given
weights with direct multiple shooting, and the plan is executed at the sensor rate
(500 Hz, activations held over each control period, the OCP integrated with the same
sub-steps so the plan and its execution agree).  A trial is: rest at the start angle
(the holding activation keeps the wrist still), the movement of duration ``T``, the
ball's impact (the paddle loses part of its velocity at once), and a relaxed
follow-through.  Babbling drives both muscles with smooth random activations.
A :class:`SensorModel` maps the two true activations to three "casually placed" EMG
channels, and the angle gets measurement noise.  Files go through
:func:`mfal.recordings.save_recording` and come back through the same loader.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq
from scipy.signal import butter, sosfiltfilt

from mfal.demonstrations import Demonstrations
from mfal.recordings import Recording, save_recording
from models import Plant, wrist
from ocp import OCP, CostBasis, hitting_basis, solve_dms

__all__ = [
    "ExperimentSettings",
    "SensorModel",
    "expert_plans",
    "hitting_problem",
    "holding_activation",
    "simulate_babbling",
    "simulate_demonstration_trials",
    "write_simulated_recordings",
]


@dataclass(frozen=True)
class SensorModel:
    """Three EMG channels from the activations ``(flexor, extensor)``.

    ``channel_i = gain_i * (mixing_i . a) + offset_i + noise_i``; row ``i`` of
    ``mixing`` is the share of each muscle a sensor picks up (the off-primary entry
    is its crosstalk).  Defaults: ``u1`` mostly the flexor, ``u2`` mostly the
    extensor, ``u3`` a mixture of both.
    """

    mixing: tuple = ((1.0, 0.05), (0.05, 1.0), (0.55, 0.45))
    gains: tuple = (1.0, 0.8, 1.3)
    offsets: tuple = (0.02, 0.01, 0.03)
    noise_std: tuple = (0.02, 0.02, 0.02)
    names: tuple = ("u1", "u2", "u3")

    def __post_init__(self):
        m = np.asarray(self.mixing, dtype=float)
        c = len(self.names)
        if m.shape != (c, 2):
            raise ValueError(f"mixing: expected shape ({c}, 2), one row per channel, got {m.shape}")
        if not np.all(np.isfinite(m)):
            raise ValueError(f"mixing: expected finite shares, got {self.mixing}")
        for name in ("gains", "offsets", "noise_std"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (c,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name}: expected {c} finite values, got {getattr(self, name)}")
        if np.any(np.asarray(self.noise_std) < 0):
            raise ValueError("noise_std: must be non-negative")

    def measure(self, activations: ArrayLike, rng: np.random.Generator) -> np.ndarray:
        """Channels (n, c) for activations (n, 2)."""
        a = np.asarray(activations, dtype=float)
        clean = a @ np.asarray(self.mixing).T * np.asarray(self.gains) + np.asarray(self.offsets)
        return clean + rng.standard_normal(clean.shape) * np.asarray(self.noise_std)


@dataclass(frozen=True)
class ExperimentSettings:
    """The simulated experiment.  Angles in degrees, times in seconds, rates in Hz.

    Defaults follow Section IV-B (target 18.4 deg, T = 0.24 s, starts 10..-30 deg, 3
    trials each, 500 Hz, 15,000 babbling samples) with the well-conditioned task scaling
    of notes.md (``Z = 0.01``, ``eps = 0.1``, ``w = (0.5, 0.03, 0.47)``).
    """

    weights: tuple = (0.5, 0.03, 0.47)
    target_deg: float = 18.4
    duration: float = 0.24
    dt: float = 0.02
    Z: float = 0.01
    eps: float = 0.1
    starts_deg: tuple = (10.0, 0.0, -10.0, -20.0, -30.0)
    trials_per_start: int = 3
    sample_rate: float = 500.0
    start_jitter_deg: float = 0.5       # std of the start angle between trials
    rest: tuple = (0.15, 0.35)          # uniform range of the still period before moving
    follow_through: float = 0.15        # relaxed (zero activation) period after impact
    ball_velocity_kept: float = 0.4     # share of the paddle's velocity kept at impact
    angle_noise_deg: float = 0.1        # std of the angle sensor
    babbling_samples: int = 15000
    babbling_bursts: int = 5
    babbling_cutoff: float = 4.0        # Hz, low-pass of the random activation drive
    babbling_gain: float = 4.0          # slope of the sigmoid mapping drive to activation
    # -correlation of the two muscles' drives: 0 independent, near 1 reciprocal (flexor up,
    # extensor down), which moves the wrist faster: above 15 rad/s 25-32 % of the time at
    # 0.95 with gain 8, against 7-8 % for independent drives with gain 4
    babbling_anticorrelation: float = 0.0

    def check_babbling(self) -> None:
        """Refuse babbling fields that cannot be simulated, naming the field."""
        for name in ("babbling_samples", "babbling_bursts"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, numbers.Real) and np.isfinite(v)
                                           and float(v).is_integer()):
                raise ValueError(f"{name}: must be a whole number, got {v!r}")
        if self.babbling_bursts < 1 or self.babbling_samples < self.babbling_bursts:
            raise ValueError("babbling_bursts: need at least one burst and one sample per burst")
        for name, lo, hi in (("babbling_cutoff", 0.0, 0.5 * self.sample_rate),
                             ("babbling_gain", 0.0, np.inf)):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, numbers.Real) and lo < v < hi):
                raise ValueError(f"{name}: must be in ({lo:g}, {hi:g}), got {v!r}")
        rho = self.babbling_anticorrelation
        if isinstance(rho, bool) or not (isinstance(rho, numbers.Real) and 0.0 <= rho < 1.0):
            raise ValueError(f"babbling_anticorrelation: must be in [0, 1), got {rho!r}")

    @property
    def horizon(self) -> int:
        """Control steps ``N`` in ``duration`` (a whole number of ``dt``)."""
        n = round(self.duration / self.dt)
        if n < 1 or abs(n * self.dt - self.duration) > 1e-9:
            raise ValueError(f"duration: {self.duration} s is not a whole number of dt={self.dt}")
        return n

    @property
    def substeps(self) -> int:
        """Sensor samples per control step (``dt * sample_rate``, a whole number)."""
        s = round(self.dt * self.sample_rate)
        if s < 1 or abs(s - self.dt * self.sample_rate) > 1e-9:
            raise ValueError(f"sample_rate: {self.sample_rate} Hz is not a whole multiple of "
                             f"1/dt = {1 / self.dt:g} Hz")
        return s

    def basis(self) -> CostBasis:
        """The hitting basis (17) of the task's target, ``Z`` and ``eps``."""
        return hitting_basis(target=np.deg2rad(self.target_deg), Z=self.Z, eps=self.eps)


def holding_activation(plant: Plant, angle: float) -> np.ndarray:
    """Activations that hold the wrist still at ``angle`` [rad], one muscle relaxed.

    The passive muscles pull towards 0; the flexor holds positive angles, the
    extensor negative ones (``brentq`` on the joint acceleration).
    """
    if angle == 0.0:
        return np.zeros(2)
    muscle = 0 if angle > 0 else 1
    f = plant.dynamics

    def accel(level: float) -> float:
        u = np.zeros(2)
        u[muscle] = level
        return float(f([angle, 0.0], u)[1])

    if np.sign(accel(0.0)) == np.sign(accel(1.0)):
        raise ValueError(f"angle: {np.rad2deg(angle):.3g} deg cannot be held with one muscle")
    u = np.zeros(2)
    u[muscle] = brentq(accel, 0.0, 1.0, xtol=1e-14)
    return u


def _solve(problem: OCP, guess=None):
    result = solve_dms(problem, initial_guess=guess)
    if not result.success:
        raise RuntimeError(f"solve_dms failed from q0={np.rad2deg(problem.x0[0]):.3g} deg: "
                           f"{result.message}")
    return result


def hitting_problem(s: ExperimentSettings, plant: Plant, start_rad: float) -> OCP:
    """The expert's OCP from ``(start_rad, 0)``: eq. (17) under ``s.weights``, sub-stepped at
    the sensor rate."""
    return OCP(plant, s.basis(), np.asarray(s.weights, float), [start_rad, 0.0], s.dt,
               s.horizon, substeps=s.substeps)


def expert_plans(settings: ExperimentSettings = ExperimentSettings()) -> Demonstrations:
    """Noise-free optimal plans from the nominal starts, at the control period (ground truth)."""
    plant = wrist()
    results = [_solve(hitting_problem(settings, plant, np.deg2rad(q))) for q in settings.starts_deg]
    return Demonstrations(np.stack([r.x for r in results]), np.stack([r.u for r in results]),
                          settings.dt)


def _execute(plant, x0, activations: np.ndarray, rate: float) -> np.ndarray:
    return plant.simulate(x0, activations[:-1], 1.0 / rate)


def simulate_demonstration_trials(settings: ExperimentSettings, sensor: SensorModel,
                                  rng: np.random.Generator) -> list[Recording]:
    """``trials_per_start`` hits from each start: jittered start, random rest, noisy sensors."""
    s, plant = settings, wrist()
    h, sub = 1.0 / s.sample_rate, s.substeps
    recordings = []
    for q_nominal in s.starts_deg:
        nominal = _solve(hitting_problem(s, plant, np.deg2rad(q_nominal)))
        for trial in range(s.trials_per_start):
            q0 = np.deg2rad(q_nominal + s.start_jitter_deg * rng.standard_normal())
            plan = _solve(hitting_problem(s, plant, q0), nominal)
            n_rest = round(rng.uniform(*s.rest) * s.sample_rate)
            n_follow = round(s.follow_through * s.sample_rate)
            hold = holding_activation(plant, q0)
            a = np.vstack([np.tile(hold, (n_rest, 1)), np.repeat(plan.u, sub, axis=0),
                           np.zeros((n_follow + 1, 2))])
            before = _execute(plant, [q0, 0.0], a[:n_rest + s.horizon * sub + 1], s.sample_rate)
            # The ball takes momentum at contact: an instantaneous loss of velocity at T.
            contact = before[-1] * [1.0, s.ball_velocity_kept]
            after = _execute(plant, contact, a[n_rest + s.horizon * sub:], s.sample_rate)
            x = np.vstack([before, after[1:]])
            angle = x[:, 0] + np.deg2rad(s.angle_noise_deg) * rng.standard_normal(len(x))
            meta = {"trial": str(trial), "start_deg": f"{q0 * 180 / np.pi:.6g}",
                    "true_impact_time": repr(n_rest * h + s.duration), "simulated": "wrist"}
            recordings.append(Recording(np.arange(len(x)) * h, angle, sensor.measure(a, rng),
                                        sensor.names, s.sample_rate, "demonstration",
                                        f"{q_nominal:g}", f"sim:demo {q_nominal:g}/{trial}", meta))
    return recordings


def simulate_babbling(settings: ExperimentSettings, sensor: SensorModel,
                      rng: np.random.Generator) -> list[Recording]:
    """``babbling_bursts`` bursts totalling ``babbling_samples`` samples of random movement."""
    s, plant = settings, wrist()
    s.check_babbling()
    rho = s.babbling_anticorrelation
    sizes = np.diff(np.linspace(0, int(s.babbling_samples), int(s.babbling_bursts) + 1)
                    .round().astype(int))
    sos = butter(2, s.babbling_cutoff, fs=s.sample_rate, output="sos")
    warmup = round(0.5 * s.sample_rate)  # settle from rest before recording starts
    recordings = []
    for b, n in enumerate(sizes):
        drive = sosfiltfilt(sos, rng.standard_normal((n + warmup, 2)), axis=0)
        if rho:  # the extensor's drive, correlated -rho with the flexor's
            d = drive / drive.std(axis=0)
            drive[:, 1] = -rho * d[:, 0] + np.sqrt(1.0 - rho**2) * d[:, 1]
        a = 1.0 / (1.0 + np.exp(-s.babbling_gain * drive / drive.std(axis=0)))
        x = _execute(plant, [0.0, 0.0], a, s.sample_rate)[warmup:]
        a = a[warmup:]
        angle = x[:, 0] + np.deg2rad(s.angle_noise_deg) * rng.standard_normal(n)
        recordings.append(Recording(np.arange(n) / s.sample_rate, angle, sensor.measure(a, rng),
                                    sensor.names, s.sample_rate, "babbling", "",
                                    f"sim:babbling {b}", {"burst": str(b), "simulated": "wrist"}))
    return recordings


def write_simulated_recordings(directory: str | Path, seed: int,
                               settings: ExperimentSettings = ExperimentSettings(),
                               sensor: SensorModel = SensorModel(),
                               fmt: str = "csv") -> list[Path]:
    """Simulate the experiment and write one file per trial into ``directory``.

    Names: ``demo_<start>deg_<trial>.<fmt>`` and ``babbling_<burst>.<fmt>``.  The same
    ``seed`` writes the same numbers.  Returns the paths, demonstrations first.
    """
    if fmt not in ("csv", "npz"):
        raise ValueError(f"fmt: must be 'csv' or 'npz', got {fmt!r}")
    rng = np.random.default_rng(seed)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for rec in simulate_demonstration_trials(settings, sensor, rng):
        name = f"demo_{float(rec.start_label):+04.0f}deg_{rec.metadata['trial']}.{fmt}"
        paths.append(save_recording(rec, directory / name))
    for rec in simulate_babbling(settings, sensor, rng):
        paths.append(save_recording(rec, directory / f"babbling_{rec.metadata['burst']}.{fmt}"))
    return paths
