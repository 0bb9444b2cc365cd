# %% [markdown]
# # 03 — Time-domain simulation, Monte Carlo ensembles and the SDO baseline (F-18)
#
# The loop of the paper, signal by signal: the plant
# $dx = [Ax + B_1u + B_2w_d + H_f(t,x)]\,dt + A_Sx\,dw$, the observer (7), the
# control $u_e = K_m x_m + K_o \tilde x_o$ (8), the EID estimate
# $\hat w = B_1^+LC(x-\tilde x_o) + u_e - u$ (9), its filter (10) and $u = u_e - y_e$ (11);
# the MRC is realised as $x_m = e + v$, $\dot v = -w_m v + w_m x_m(t-P)$ with $e = r - x$.
#
# This tutorial simulates the F-18 example with the paper's gains
#
# * with and without EID (the paper's Figs. 2-6) and measures the tracking error per window,
# * checks the default integrator against Euler-Maruyama on the stiff loop,
# * runs a Monte Carlo ensemble with bands and window statistics,
# * compares the EID estimate with the stochastic-disturbance-observer baseline (Fig. 7).
#
# Set `EIDMRC_QUICK=1` for a short horizon, a coarse step and few paths (the test suite
# does). Figures are saved as `03_*.png` in the output folder `OUT` (`$EIDMRC_OUT` or a
# temporary folder).

# %%
import os
import tempfile
from pathlib import Path

import numpy as np

from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.integrators import euler_stable_step
from eidmrc_toolbox.plots.time import (
    plot_control,
    plot_disturbance_estimates,
    plot_ensemble,
    plot_estimate_comparison,
    plot_tracking,
    plot_tracking_error,
)
from eidmrc_toolbox.sdo import simulate_sdo
from eidmrc_toolbox.simulate import eid_mrc_system, simulate, simulate_ensemble

QUICK = os.environ.get("EIDMRC_QUICK") == "1"
# files go to $EIDMRC_OUT or a fresh temporary folder, never the working folder
OUT = Path(os.environ.get("EIDMRC_OUT") or tempfile.mkdtemp(prefix="eidmrc_03_"))
OUT.mkdir(parents=True, exist_ok=True)
T_FINAL = 20.0 if QUICK else 60.0  # the ramps start at 15 s (and stop at 45 s)
DT = 1e-3 if QUICK else 1e-4
N_PATHS = 8 if QUICK else 200
WINDOWS = [(10.0, 15.0), (15.0, 20.0)] if QUICK else [(10.0, 15.0), (35.0, 45.0), (55.0, 60.0)]

ex = f18(t_final=T_FINAL)
gains = ex.paper_gains

# %% [markdown]
# ## 1. A stiff loop
#
# With the paper's gains the loop's linear drift has an eigenvalue near $-5.5\cdot10^4$:
# Euler-Maruyama is stable only for $\Delta t < 2/5.5\cdot10^4 \approx 3.6\cdot10^{-5}$ s.
# The default `method="exponential"` integrates the linear drift exactly over a step
# ($e^{M\Delta t}$, references and delayed $x_m$ as first-order holds, Euler-Maruyama only
# for the noise), so the step is chosen for accuracy, not stability.

# %%
M = eid_mrc_system(ex, gains).M
lam = np.linalg.eigvals(M)
print("fastest eigenvalue:", lam[np.argmin(lam.real)].real)
print(f"Euler-Maruyama stability limit: dt < {euler_stable_step(M):.3g} s; here dt = {DT:g}")

# %% [markdown]
# ## 2. With and without EID (Figs. 2, 3, 5, 6)
#
# Same seed, so both runs see the same Wiener path.

# %%
runs = {
    "With EID": simulate(ex, gains, eid=True, dt=DT, seed=2026),
    "Without EID": simulate(ex, gains, eid=False, dt=DT, seed=2026),
}
print(f"{'window':>14} | RMS e (with EID)  | RMS e (without EID)")
for w in WINDOWS:
    a, b = (runs[k].rms(w)[0] for k in runs)
    print(f"[{w[0]:4.0f}, {w[1]:4.0f}) | {a[0]:.4f} {a[1]:.4f}     | {b[0]:.4f} {b[1]:.4f}")

fig_track = plot_tracking(runs).figure
fig_track.savefig(OUT / "03_tracking.png")

# %%
fig_err = plot_tracking_error(runs).figure
fig_err.savefig(OUT / "03_tracking_error.png")
fig_u = plot_control(runs).figure
fig_u.savefig(OUT / "03_control.png")

# %% [markdown]
# ## 3. Disturbance estimates (Fig. 4)
#
# `w_hat` is the EID estimate (9), `ye` its filtered version that is fed back; `d_eq`
# is $B_1^+B_2w_d$, the part of the equivalent input disturbance due to $w_d$ (here
# $B_2 = B_1$, so $d_{eq} = w_d$). The estimates also contain $H_f$ and the noise.

# %%
fig_d = plot_disturbance_estimates(runs["With EID"]).figure
fig_d.savefig(OUT / "03_disturbance_estimates.png")

# %% [markdown]
# ## 4. The integrator against Euler-Maruyama
#
# Noise-free, over two periods: the exponential method at a step Euler-Maruyama cannot
# take against Euler-Maruyama at a step ten times smaller. (The exponential method is
# exact before $t = P$; at $t = P$ the stiff initial transient echoes through the delay
# line, where the held delayed input is first-order accurate.)

# %%
short = f18(t_final=0.5 if QUICK else 4.0)
fine = simulate(short, gains, dt=1e-4, noise=False, record_every=10)
em = simulate(short, gains, dt=1e-5, noise=False, method="euler", record_every=100)
print("max |x_exponential - x_euler| =", float(np.abs(fine.x - em.x).max()))

# %% [markdown]
# ## 5. Monte Carlo
#
# `simulate_ensemble` keeps statistics, not paths: mean and standard deviation (merged
# chunk by chunk), exact quantiles over paths at the recorded times, and per-path RMS and
# peaks per window at full resolution. Path $i$ draws its noise from
# `SeedSequence(entropy, spawn_key=(i,))`, so the numbers do not depend on the chunk size
# or on an `executor` (e.g. `concurrent.futures.ProcessPoolExecutor` or a Dask
# `Client.get_executor()`).

# %%
stats = simulate_ensemble(
    ex, gains, dt=DT, n_paths=N_PATHS, seed=7, windows=WINDOWS, progress=not QUICK
)
for row in stats.window_table("e"):
    print(
        row["window"],
        "RMS e mean over paths:",
        np.round(row["rms_mean"], 4),
        "spread:",
        np.round(row["rms_std"], 4),
        "worst peak:",
        np.round(row["peak_max"], 3),
    )
fig_band = plot_ensemble(stats, "e", kind="quantile").figure
fig_band.savefig(OUT / "03_ensemble_error_band.png")

# %% [markdown]
# ## 6. EID against the SDO baseline (Fig. 7)
#
# The SDO of ref. [13] (not available) is implemented in the standard DOBC form:
# $\hat\xi = v - Lx$, $\dot v = (G + LB_1V)(v - Lx) + L(Ax + B_1u + H_f)$,
# $\hat d = V\hat\xi$, $u = Kx - \hat d$, with the paper's $K, L, G, V$. Its loop is
# stable, but the printed $L$ is nearly rank one, so the observer hardly sees the second
# disturbance direction.

# %%
sdo = simulate_sdo(ex, ex.sdo, dt=DT, seed=2026)
eid_run = runs["With EID"]
window = WINDOWS[-1] if QUICK else (35.0, 45.0)
mask = eid_run.window_mask(window)
for label, est in (("EID ye", eid_run.ye), ("EID w_hat", eid_run.w_hat), ("SDO d_hat", sdo.d_hat)):
    err = np.sqrt(((est - eid_run.d_eq)[mask, 0] ** 2).mean(axis=0))
    print(f"{label:>9}: RMS estimation error on {window} = {np.round(err, 3)}")
static = ex.sdo.V @ np.linalg.solve(ex.sdo.error_matrix(ex.plant), ex.sdo.L @ ex.plant.B1)
print("SDO steady-state map d -> d_hat for a constant d:\n", np.round(static, 4))
fig_cmp = plot_estimate_comparison(eid_run, sdo).figure
fig_cmp.savefig(OUT / "03_eid_vs_sdo.png")
