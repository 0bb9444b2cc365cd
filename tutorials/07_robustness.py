# %% [markdown]
# # 07 — Robustness: how the paper's gains and the toolbox's design hold up (F-18)
#
# A design is certified for *the* plant. This tutorial asks what happens when the plant
# is not quite the one designed for: every sample perturbs the F-18 model relatively —
# entries of $A$ (5 %), the actuator gains (columns of $B_1$, 3 %), the MRC delay-line
# length $P$ (2 %) and the disturbance amplitudes (20 %) — while the controller (observer,
# EID estimator, MRC gains) keeps the nominal model. For each sample
# `robustness_study` checks stability of the delay loop (the small-gain test, then the
# rightmost characteristic roots where that test does not certify it) and simulates the
# stable ones to measure the RMS tracking error.
#
# Samples are seeded one by one (`SeedSequence.spawn`), so a study is reproducible and
# can run on a Dask cluster (`executor=client`) or resume from a checkpoint folder with
# the same numbers. Set `EIDMRC_QUICK=1` for a few samples (the test suite does). Files go
# to `OUT` (`$EIDMRC_OUT` or a temporary folder).

# %%
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

from eidmrc_toolbox import design_eid_mrc
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.plots.robustness import plot_robustness
from eidmrc_toolbox.studies import PlantUncertainty, robustness_study

QUICK = os.environ.get("EIDMRC_QUICK") == "1"
OUT = Path(os.environ.get("EIDMRC_OUT") or tempfile.mkdtemp(prefix="eidmrc_07_"))
OUT.mkdir(parents=True, exist_ok=True)
N_SAMPLES = 6 if QUICK else 400
T_FINAL = 20.0
WINDOWS = [(10.0, 15.0), (15.0, 20.0)]  # before and while the ramp disturbances act

ex = f18(t_final=T_FINAL)
design = design_eid_mrc(ex.plant, ex.mrc, ex.eid, **ex.paper_parameters.as_kwargs())
print(design.status)

# %% [markdown]
# ## 1. The uncertainty, a frozen and validated specification

# %%
uncertainty = PlantUncertainty(A=0.05, actuator=0.03, period=0.02, disturbance=0.2)
print(uncertainty)

# %% [markdown]
# ## 2. The study, for both sets of gains
#
# `executor=None` runs here; pass a `dask.distributed.Client` (or a scheduler address)
# to spread the blocks of samples over a cluster, and `checkpoint=OUT / "paper"` to make
# the run resumable. `max_nodes` caps the spectral discretisation of the uncertified
# samples (a sample that would need more is flagged `converged=False`).

# %%
results = {}
for label, gains in (("paper gains", ex.paper_gains), ("toolbox design", design.gains)):
    results[label] = robustness_study(
        ex,
        gains,
        uncertainty,
        n_samples=N_SAMPLES,
        seed=2019,
        windows=WINDOWS,
        dt=1e-3,
        max_nodes=120 if QUICK else 300,
    )
    print(label, results[label])

# %% [markdown]
# ## 3. Probability of stability, cost quantiles, worst samples
#
# The cost of a sample is its largest window RMS of $e = r - x$; unstable samples count as
# `inf`. The worst samples name the perturbation that hurt (look at `delta["actuator"]`:
# the paper's gains tolerate only about 1.5 % gain error at the first actuator).

# %%
for label, res in results.items():
    s = res.summary()
    print(
        f"{label}: P(stable) = {s['probability_stable']:.3f}, 95 % interval "
        f"{s['stability_interval_95']}, cost quantiles {s['cost_quantiles']}"
    )
    worst = res.worst(1)[0]
    print(
        "   worst sample", worst["index"], worst["status"], "actuator", worst["delta"]["actuator"]
    )

# %%
cplt = plot_robustness(results, title="F-18 under plant uncertainty")
cplt.figure.savefig(OUT / "07_robustness.png", dpi=110, bbox_inches="tight")
plt.show()
