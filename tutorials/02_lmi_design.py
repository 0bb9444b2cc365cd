# %% [markdown]
# # 02 — LMI design of the EID-based MRC gains (F-18)
#
# Theorem 3.1 of the paper turns the Lyapunov–Krasovskii functional
#
# $$V = \hat\Psi^\top \bar P \hat\Psi
#     + \int_{t-P}^{t} \hat\Psi^\top(s)\, \bar Q\, \hat\Psi(s)\, ds$$
#
# into LMIs in
# $\tilde X = \bar P^{-1} = \mathrm{diag}(\sigma X_1, \rho \tilde X_2, X_3, \gamma X_4)$,
# $\tilde Y = \bar Q^{-1}$ and $W_1 = K_o X_1$, $W_2 = L X_2$, $W_3 = K_m X_4$, with the
# structure constraint $C \tilde X_2 = X_2 C$. `design_eid_mrc` solves them and then
# **verifies the gains without trusting the solver**: it rebuilds the closed loop (14) from
# the gains, recomputes the LMI in numpy with the solver's certificate, and checks the
# delay loop's stability.
#
# Two formulations:
#
# * `"exact"` keeps the term $\tilde X \bar Q \tilde X$ (one more Schur complement) and
#   imposes $C\tilde X_2 = X_2 C$ exactly (SVD parametrisation): its certificate proves
#   mean-square stability.
# * `"paper"` is the theorem as printed (typos fixed): no $\tilde X \bar Q \tilde X$, the
#   vacuous (15) and the $\beta$-relaxation of (16).
#
# Set `EIDMRC_QUICK=1` for a short run (the test suite does). The figure is saved as
# `02_cutoff_sweep.png` in the output folder `OUT` (`$EIDMRC_OUT` or a temporary folder).

# %%
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from eidmrc_toolbox import closed_loop
from eidmrc_toolbox.design.cutoff import select_cutoff, sweep_cutoff
from eidmrc_toolbox.design.designer import design_eid_mrc
from eidmrc_toolbox.design.mean_square import mean_square_lmi
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.spectrum import delay_independent_check

QUICK = os.environ.get("EIDMRC_QUICK") == "1"
# files go to $EIDMRC_OUT or a fresh temporary folder, never the working folder
OUT = Path(os.environ.get("EIDMRC_OUT") or tempfile.mkdtemp(prefix="eidmrc_02_"))
OUT.mkdir(parents=True, exist_ok=True)
SWEEP_POINTS = 8 if QUICK else 40

ex = f18()
params = ex.paper_parameters.as_kwargs()  # sigma = rho = 1, gamma = 1e-6, eps = 1e-4, beta = 1e-3
print(params)


def norms(g):
    return "  ".join(
        f"||{k}|| = {np.linalg.norm(getattr(g, k), 2):9.3g}" for k in ("Ko", "Km", "L")
    )


# %% [markdown]
# ## 1. The exact formulation with the paper's parameters

# %%
res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, **params)
v = res.verification
print("status:", res.status, "| solver:", res.solver.solver, res.solver.status)
print(
    f"reduced LMI: {res.solver.lmi_dimension} x {res.solver.lmi_dimension}, "
    f"{res.solver.num_variables} scalar variables"
)
print(
    f"timings: build {1e3 * res.timings.build:.1f} ms, solve {1e3 * res.timings.solve:.1f} ms, "
    f"verify {1e3 * res.timings.verify:.1f} ms"
)
print(f"LMI rebuilt from the closed loop: max eigenvalue {v.lmi_max_eig:.3g} (margin {v.margin:g})")
print(
    f"solver block vs Ahat X~ + X~ Ahat' of the rebuilt loop: relative gap "
    f"{v.derivation_residual:.1e}"
)
print(
    "stable for every delay:",
    v.delay_independent,
    "| mean-square certified:",
    v.mean_square_certified,
    f"({v.mean_square_source})",
)
print("notes:", *v.notes, sep="\n  ")
print(norms(res.gains))

# %% [markdown]
# The verification's spectrum uses at most `spectrum_max_nodes = 48` Chebyshev nodes. With
# gains of order 1e5 the rightmost roots of this loop sit at $-0.86 \pm 474j$, which needs
# about 650 nodes, so the spectrum does **not** converge: `spectral_abscissa` is then `None`
# and the unconverged value is kept only as `spectral_abscissa_estimate` (it misses those
# roots, so it is not a bound). Stability is decided by the delay-independent check, which
# the exact certificate implies. (`spectrum=True, spectrum_max_nodes=800` computes the true
# abscissa, at a cost of seconds to a minute.)

# %%
print(
    f"spectrum converged: {v.spectrum_converged}; spectral_abscissa = {v.spectral_abscissa}; "
    f"estimate (48 nodes) = {v.spectral_abscissa_estimate:.4f}"
)

# %% [markdown]
# **The nonlinearity.** Theorem 3.1 certifies the loop (14) with $H_f = 0$: the paper counts
# $H_f$ in the lumped disturbance. The F-18 example has $H_f = 0.1\,x_1$, a
# `LinearStateCoupling`, so the verification also checks the loop that is actually
# simulated, `closed_loop(..., hf="linear")` (plant $A + H$, observer $A$). A linear $H_f$
# that destabilises it fails verification; a general callable $H_f$ is only noted.

# %%
hv = v.hf_loop
print(
    f"Hf model: {v.hf_model}; loop with Hf stable for every delay: {hv.delay_independent} "
    f"(peak {hv.delay_independent_peak:.3f}); spectrum converged: {hv.spectrum_converged}"
)

# %% [markdown]
# ## 2. Against the paper's printed gains
#
# The feasibility problem leaves the gains wherever the solver lands: of the same order
# as the paper's (1e4 to 1e6), not the same numbers. The printed gains themselves pass the
# independent checks: the loop is stable for every delay and the *analysis* LMI (gains
# fixed, full $\bar P$, $\bar Q$) finds a mean-square certificate.

# %%
paper = ex.paper_gains
print("designed:", norms(res.gains))
print("paper:   ", norms(paper))
cl_paper = closed_loop(ex.plant, ex.mrc, ex.eid, paper)
prob, _, _ = mean_square_lmi(cl_paper)
prob.solve(solver="CLARABEL")
print(
    "paper gains: stable for every delay:",
    delay_independent_check(cl_paper).stable_for_all_delays,
    "| analysis LMI:",
    prob.status,
)

# %% [markdown]
# ## 3. The paper's formulation, honestly
#
# As printed, the LMI lacks $\tilde X \bar Q \tilde X$: a small $\tilde Y$ satisfies it
# while $\bar Q = \tilde Y^{-1}$ is huge, so it does not bound the Lyapunov derivative.
# For F-18 the solver's gains satisfy the printed LMI, yet the loop they give is
# **unstable**; the verification says so instead of returning them.

# %%
bad = design_eid_mrc(
    ex.plant, ex.mrc, ex.eid, formulation="paper", structure="svd", raise_on_failure=False, **params
)
bv = bad.verification
print("status:", bad.status)
print(
    f"printed LMI (rebuilt): {bv.lmi_max_eig:.3g}   exact LMI with its certificate: "
    f"{bv.exact_lmi_max_eig:.3g}"
)
print(
    f"spectral abscissa: {bv.spectral_abscissa:.4f} (the spectrum converged: "
    f"{bv.spectrum_converged})"
)
print("reasons:", *bv.reasons, sep="\n  ")

# %% [markdown]
# ## 4. Practical gains: `objective="min_gain"` with a decay rate
#
# `min_gain` bisects on $\kappa$ for the smallest caps $\|K_o\|, \|K_m\|, \|L\| \le \kappa w$
# that still admit a certificate (sufficient conditions $\|V\| \le \kappa c$,
# $\tilde X_{\rm block} \succeq c I$, with $c$ a variable). Without a decay rate the
# smallest gains leave the $x_m$ roots next to $s = 0$ (the repetitive controller's
# internal model), so ask for one: `decay_rate` $= \alpha$ certifies $\mathrm{Re}\,s \le -\alpha$.

# %%
for alpha in (0.01,) if QUICK else (1e-3, 0.01, 0.1):
    mg = design_eid_mrc(ex.plant, ex.mrc, ex.eid, objective="min_gain", decay_rate=alpha)
    mv = mg.verification
    if mv.spectrum_converged:
        absc = f"{mv.spectral_abscissa:.4f}"
    elif mv.spectral_abscissa_estimate is not None:
        absc = f"~{mv.spectral_abscissa_estimate:.4f} (unconverged estimate)"
    else:
        absc = "not computed"
    print(
        f"decay_rate {alpha:5g}: {mg.status}, kappa = {mg.solver.gain_scale:8.3g} "
        f"({mg.solver.num_solves} solves), abscissa {absc}\n   {norms(mg.gains)}"
    )

# %% [markdown]
# ## 5. Cutoff selection
#
# A larger MRC cutoff tracks more harmonics but needs larger gains. `select_cutoff`
# bisects on the scale $s$ of $w_m \to s\,w_m$ for the largest cutoff at which gains below
# `gain_bound` (here 100) with decay rate $10^{-3}$ are certified; the problem is compiled
# once (the scale is a cvxpy parameter, DPP).

# %%
kw = dict(gain_bound=100.0, decay_rate=1e-3)
sel = select_cutoff(ex.plant, ex.mrc, ex.eid, scales=(0.01, 1.0), **kw)
print(
    f"selected scale {sel.scale:.4f}: wm = {np.diag(sel.mrc.wm).round(2)} rad/s, "
    f"bracket {sel.bracket}, {len(sel.history)} solves, design {sel.design.status}"
)
print(norms(sel.design.gains))

sw = sweep_cutoff(ex.plant, ex.mrc, ex.eid, np.geomspace(0.01, 1.0, SWEEP_POINTS), **kw)
fig, ax = plt.subplots(figsize=(6, 3.5))
for i, name in enumerate(("Ko", "Km", "L")):
    ax.semilogx(
        sw.scales[sw.feasible],
        [p.gain_norms[i] for p in sw.points if p.feasible],
        "o-",
        label=f"||{name}||",
    )
ax.axvline(sel.scale, color="k", ls="--", lw=1, label="selected")
ax.set_xlabel("cutoff scale s (wm -> s wm)")
ax.set_ylabel("gain norm (feasible points)")
ax.set_title("F-18: certified gains under cap 100, decay 1e-3")
ax.legend()
fig.tight_layout()
fig.savefig(OUT / "02_cutoff_sweep.png", dpi=110)
print(
    f"feasible at {int(sw.feasible.sum())} of {sw.scales.size} scales; "
    f"median re-solve {1e3 * np.median(sw.wall_times):.1f} ms"
)
