# %% [markdown]
# # 01 — Frequency-domain design: MRC low-pass, delay line and EID filter (F-18)
#
# The modified repetitive controller (MRC) of the paper is the internal model
#
# $$X_m(s) = \frac{E(s)}{1 - M_{rc}(s)\,e^{-sP}}, \qquad M_{rc}(s) = w_m (sI + w_m)^{-1},$$
#
# a period-$P$ signal generator whose loop gain is lowered by the low-pass $M_{rc}$ above
# its cutoff. The EID estimator filters the disturbance estimate through $F_e(s)$.
# This tutorial builds both for the F-18 example ($P = 2$ s, $w_m = \mathrm{diag}(250, 100)$,
# $F_e = \mathrm{diag}(100/(s+101), 50/(s+51))$) and answers:
#
# * up to which frequency is $|M_{rc}| \approx 1$ (the paper's band $[0, \bar\omega_c]$)?
# * how close is the MRC to a pure repetitive controller at each harmonic of $2\pi/P$?
# * can a Padé approximation of $e^{-sP}$ stand in for the delay? (No, here.)
# * what does the cutoff trade?
#
# Set `EIDMRC_QUICK=1` for coarse grids (the test suite does). Figures are saved as
# `01_*.png` in the output folder `OUT` (`$EIDMRC_OUT` or a temporary folder) and shown
# inline when run as a notebook.

# %%
import os
import tempfile
import warnings
from pathlib import Path

import control
import numpy as np

from eidmrc_toolbox import PadeRangeWarning
from eidmrc_toolbox.eid import eid_estimator
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.frequency import cutoff_tradeoff, harmonic_precision
from eidmrc_toolbox.mrc import MAX_PADE_ORDER, pade_order, pade_validity
from eidmrc_toolbox.plots.frequency import (
    plot_cutoff_tradeoff,
    plot_eid_filter,
    plot_internal_model,
    plot_lowpass,
)

QUICK = os.environ.get("EIDMRC_QUICK") == "1"
# files go to $EIDMRC_OUT or a fresh temporary folder, never the working folder
OUT = Path(os.environ.get("EIDMRC_OUT") or tempfile.mkdtemp(prefix="eidmrc_01_"))
OUT.mkdir(parents=True, exist_ok=True)
POINTS = 150 if QUICK else 2000  # log-spaced frequencies of the internal-model grid

ex = f18()
mrc, eid = ex.mrc, ex.eid
print(f"P = {mrc.period} s, w0 = 2 pi / P = {mrc.fundamental:.4f} rad/s")
print("wm =", np.diag(mrc.wm), " Fe(0) =", np.round(np.diag(eid.dc_gain), 4))

# %% [markdown]
# ## 1. The blocks as python-control systems
#
# Signal names follow the realisation `xm = e + v`, `dv/dt = -wm v + wm xm(t - P)`:
# the delay maps `xm -> xmd`, the low-pass `xmd -> v`, the internal model `e -> xm`;
# the filter maps `w_hat -> ye`.

# %%
Mrc = mrc.lowpass()
Fe = eid.system()
print(Mrc.input_labels, "->", Mrc.output_labels, "| DC gain", np.diag(Mrc.dcgain()))
print(Fe.input_labels, "->", Fe.output_labels, "| DC gain", np.round(np.diag(Fe.dcgain()), 4))

# %%
fig_mrc = plot_lowpass(mrc).figure
fig_mrc.savefig(OUT / "01_mrc_bode.png")

# %%
fig_fe = plot_eid_filter(eid).figure
fig_fe.savefig(OUT / "01_eid_filter_bode.png")

# %% [markdown]
# ## 2. Bandwidth: where $|M_{rc}(j\omega)| \ge 1 - \mathrm{tol}$
#
# For a diagonal $w_m$ the closed form is $\omega_c = w_{m,i}\sqrt{1/(1-\mathrm{tol})^2 - 1}$:
# about a third of the cutoff for tol = 5 %.

# %%
for tol in (0.01, 0.05, 0.1):
    bw = mrc.bandwidth(tol)
    print(
        f"tol = {tol:4.2f}: band = {np.round(bw, 2)} rad/s "
        f"= {np.round(bw / mrc.fundamental, 1)} harmonics"
    )

# %% [markdown]
# ## 3. Harmonic precision
#
# At a harmonic $h\omega_0$ the delay is exactly 1, so the internal model differs from a
# pure repetitive controller only by $|1 - M_{rc}(jh\omega_0)| = h\omega_0/|jh\omega_0 + w_m|$;
# its gain there is the inverse, and $M_{rc}$ lags by $\arctan(h\omega_0/w_m)$.

# %%
precision = harmonic_precision(mrc, harmonics=8)
print(precision)

# %% [markdown]
# The exact internal model (with $e^{-j\omega P}$ itself) shows the comb of resonances
# just below the harmonics:

# %%
omega = mrc.frequency_grid(points=POINTS, upper=20 * mrc.fundamental)
G = mrc.internal_model(omega=omega)  # control.FrequencyResponseData, exact delay
at_harmonics = mrc.internal_model(omega=mrc.harmonics(3))
print("|G(j h w0)|, channel 0:", np.round(np.abs(at_harmonics.frdata[0, 0]), 2))

# %% [markdown]
# ## 4. Padé or exact?
#
# The $[N/N]$ Padé approximant is all-pass, so only its phase is wrong; it follows
# $e^{-sP}$ within 1 % only while $\omega P \le c(N)$, roughly $1.5N - 1$. The paper's
# cutoffs need $\omega P = 500$ rad: far beyond any well-conditioned order.

# %%
for n in (2, 6, 12):
    print(f"order {n:2d}: valid up to {pade_validity(n, mrc.period):6.3f} rad/s")
print(f"needed: {mrc.cutoff_max * mrc.period:g} rad of delay phase at the cutoff")
try:
    pade_order(mrc.cutoff_max, mrc.period)
except ValueError as err:  # InputError is a ValueError
    print("pade_order:", err)

with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always", PadeRangeWarning)
    G_pade = mrc.internal_model("pade", order=MAX_PADE_ORDER)
print("warning:", caught[0].message if caught else "none")
print(
    "Padé internal model:",
    G_pade.nstates,
    "states; is a StateSpace:",
    isinstance(G_pade, control.StateSpace),
)

# %% [markdown]
# Exact (solid) against Padé order 12 (dashed): they agree up to the marked validity
# frequency and part ways after it.

# %%
fig_im = plot_internal_model(mrc, omega, order=MAX_PADE_ORDER).figure
fig_im.savefig(OUT / "01_internal_model_bode.png")

# %% [markdown]
# ## 5. The cutoff trade-off
#
# A higher cutoff tracks more harmonics precisely but widens the band in which the
# repetitive loop keeps gain near one — and the delay phase $\omega_c P$ the stabilising
# feedback must cope with there.

# %%
table = cutoff_tradeoff(mrc.period, [25.0, 50.0, 100.0, 250.0, 500.0], harmonics=5)
print(table)

# %%
fig_tradeoff = plot_cutoff_tradeoff(table).figure
fig_tradeoff.savefig(OUT / "01_cutoff_tradeoff.png")

# %% [markdown]
# ## 6. The EID estimator
#
# Observer (7), estimate (9) and filter (10) as one `StateSpace` with inputs `(u, y)` and
# outputs `(xo, w_hat, ye)`. Closing it with the plant, the DC gain from a constant input
# disturbance to `w_hat` tells how much of it is estimated.

# %%
est = eid_estimator(ex.plant, eid, ex.paper_gains.L)
loop = control.interconnect(
    [ex.plant.to_statespace(), est],
    inputs=["wd[0]", "wd[1]"],
    outputs=["w_hat[0]", "w_hat[1]"],
    check_unused=False,
)
W = np.asarray(loop.dcgain())
print("estimation loop stable:", bool(np.all(np.linalg.eigvals(loop.A).real < 0)))
print("DC gain wd -> w_hat:\n", np.round(W, 4))
effect = np.linalg.norm(ex.plant.B1 @ W - ex.plant.B2, 2) / np.linalg.norm(ex.plant.B2, 2)
print(f"relative error of the equivalent disturbance's effect on the state: {effect:.2e}")

# %% [markdown]
# The gain is far from the identity in the weak direction of $B_1$ (singular values
# 19.7 and 2.3e-3), yet $B_1 \hat w \approx B_2 d$: the estimate is *equivalent* —
# it reproduces the disturbance's effect on the state, which is all the EID needs.
