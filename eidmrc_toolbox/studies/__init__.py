"""Studies: many runs of the layers below, on one machine or a Dask cluster.

* :func:`run_ensemble` — Monte Carlo statistics in blocks of paths, reduced where
  they run, resumable from a checkpoint folder;
* :func:`robustness_study` — probability of stability and tracking performance
  of fixed gains under sampled plant uncertainty (:class:`PlantUncertainty`);
* :func:`parameter_sweep` and :func:`cutoff_sweep` — sweeps over an executor,
  one compiled problem per block of points;
* :func:`open_runner` — the one way to run: ``executor=None`` (serial), any
  ``concurrent.futures.Executor``, a ``dask.distributed.Client`` or a
  scheduler address.

Results are bitwise identical across executors for the same seed and block size.
"""

from .checkpoint import CheckpointFolder
from .ensembles import DEFAULT_BLOCK_SIZE, run_ensemble, system_statistics
from .executors import Runner, TaskError, WorkerLostError, open_runner
from .robustness import (
    PlantUncertainty,
    RobustnessResult,
    ScaledSignal,
    mismatched_system,
    perturbed_scenario,
    robustness_study,
    sample_perturbation,
)
from .sweeps import CutoffSweepPoint, cutoff_sweep, parameter_sweep

__all__ = [
    "DEFAULT_BLOCK_SIZE",
    "CheckpointFolder",
    "CutoffSweepPoint",
    "PlantUncertainty",
    "RobustnessResult",
    "Runner",
    "ScaledSignal",
    "TaskError",
    "WorkerLostError",
    "cutoff_sweep",
    "mismatched_system",
    "open_runner",
    "parameter_sweep",
    "perturbed_scenario",
    "robustness_study",
    "run_ensemble",
    "sample_perturbation",
    "system_statistics",
]
