# %% [markdown]
# # 04 — Reproducing the paper's F-18 results
#
# One call does what the command `eidmrc reproduce f18 --out DIR` does: it designs the gains
# with Theorem 3.1 (the exact formulation, with the paper's sigma, rho, gamma, eps, beta),
# takes the paper's printed gains beside them, simulates the loop with and without EID and
# the SDO baseline on the same Wiener path, writes the paper's Figs. 2-7 per gain set and a
# JSON summary (RMS and peak tracking errors per window, estimation errors, stability).
#
# Set `EIDMRC_QUICK=1` for a 20 s horizon at `dt = 1e-3` (the test suite does); the full run
# is 60 s at `dt = 1e-4`. Output goes to `$EIDMRC_OUT` or a fresh temporary folder, never
# the working folder.

# %%
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from eidmrc_toolbox.reproduce import reproduce_f18

QUICK = os.environ.get("EIDMRC_QUICK") == "1"
OUT = Path(os.environ.get("EIDMRC_OUT") or tempfile.mkdtemp(prefix="eidmrc_04_"))
summary = reproduce_f18(OUT, gains="both", quick=QUICK, progress=print)

# %% [markdown]
# ## Tracking error per window
#
# The windows are before the ramp disturbances start (10-15 s), late in them (35-45 s) and
# after them (55-60 s). Without EID the loop still tracks the periodic reference, but the
# ramps leave a steady error; with EID their equivalent input disturbance is cancelled.

# %%
for label, gs in summary["gain_sets"].items():
    for mode in ("with_eid", "without_eid"):
        for row in gs["tracking_error"][mode]:
            rms = np.round(row["rms"], 4)
            print(f"{label:>6} {mode:<11} window {row['window']}: RMS e = {rms}")

# %% [markdown]
# ## Stability of each gain set
#
# The delay spectrum's rightmost roots and the delay-independent (small-gain) check, from
# `eidmrc_toolbox.spectrum`; `fastest_mode` is why the simulator integrates the linear part
# exactly (the paper's gains put a closed-loop eigenvalue near -5.5e4).

# %%
for label, gs in summary["gain_sets"].items():
    st = gs["stability"]
    print(
        f"{label:>6}: abscissa {st['spectral_abscissa']:.4f}, "
        f"stable for all delays {st['stable_for_all_delays']}, "
        f"fastest mode {st['fastest_mode']:.3g}"
    )

# %% [markdown]
# ## Disturbance estimates: EID against SDO (Fig. 7)
#
# RMS of the estimate minus the equivalent input disturbance `d_eq = B1+ B2 wd` while the
# ramps act. The SDO is designed for an exogenous model `dxi = G xi dt` and the paper's
# printed observer gain is nearly rank one, so it misses the second channel.

# %%
print("SDO d_hat  :", np.round(summary["sdo"]["estimation_rms"], 3))
for label, gs in summary["gain_sets"].items():
    print(f"{label:>6} EID ye :", np.round(gs["estimation_rms"]["eid_ye"], 3))

# %% [markdown]
# The figures are in `OUT/paper/` and `OUT/design/`; Figs. 2 and 7 of the designed gains:

# %%
for label, gs in summary["gain_sets"].items():
    print(label, gs["figures"])
fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
for ax, name in zip(axes, ("fig2_tracking_r1.png", "fig7_eid_vs_sdo.png"), strict=True):
    ax.imshow(plt.imread(OUT / "design" / name))
    ax.set_axis_off()
fig.tight_layout()
