"""amber: AMBER-3M bipedal locomotion from Python.

The Rust crates of the repository, built into this package by maturin through PyO3
(``pip install ./python``):

- ``Model``: the planar robot model: D(q), h(q, qd), feet, contact Jacobians, eq. 14 torques and
  eq. 16 dynamics with their exact derivatives, the impact map of eqs. 6-8.
- ``synthesize``, ``GaitLibrary``, ``Gait``, ``stability``: HZD gait synthesis over Ipopt, gait
  libraries, gait evaluation at a time or phase, Poincare stability.
- ``Mpc``, ``Plan``: the whole-body NMPC built from settings, solved from a state.
- ``run_mujoco``: a lock-step MuJoCo closed-loop walk, its summary and traces.
- ``RobustCampaign``, ``trial_seed``: one trial of ``amber eval robust`` as a pure function of
  (spec, seed, trial, controller), returning the CSV row the CLI writes (see
  ``examples/ray_campaign.py``).
- ``PushExperiment``, ``push_trial``: one push trial of ``amber eval push`` (Table II) as a
  pure function of (experiment, controller, horizon, force), returning the trials.csv row the
  CLI writes; the CLI's force sweep is a loop over it.

Arrays are numpy arrays (float64); errors are ``AmberError`` and its subclasses (bad shapes
and values: ``ValueError``).
"""

from typing import Any, Dict, Optional

from ._amber import (  # noqa: F401
    NJ,
    NQ,
    NU,
    NX,
    AmberError,
    CampaignError,
    Gait,
    GaitError,
    GaitLibrary,
    Model,
    ModelError,
    Mpc,
    MpcError,
    Plan,
    PushExperiment,
    RobustCampaign,
    SimulationError,
    SynthesisError,
    __version__,
    run_mujoco,
    stability,
    synthesize,
    trial_seed,
)

__all__ = [
    "NJ",
    "NQ",
    "NU",
    "NX",
    "AmberError",
    "CampaignError",
    "Gait",
    "GaitError",
    "GaitLibrary",
    "Model",
    "ModelError",
    "Mpc",
    "MpcError",
    "Plan",
    "PushExperiment",
    "RobustCampaign",
    "SimulationError",
    "SynthesisError",
    "__version__",
    "push_trial",
    "run_mujoco",
    "stability",
    "synthesize",
    "trial_seed",
]


def push_trial(
    controller: str, horizon: Optional[float], force: float, threads: int = 1, **experiment: Any
) -> Dict[str, Any]:
    """One push trial of ``amber eval push``: ``PushExperiment(**experiment).trial(controller,
    horizon, force, threads)`` (a dict: survived, reason, steps, ..., row). For a sweep of
    forces, make the ``PushExperiment`` once (it loads the gait library) and call its ``trial``."""
    return PushExperiment(**experiment).trial(controller, horizon, force, threads)
