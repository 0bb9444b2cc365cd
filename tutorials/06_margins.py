# %% [markdown]
# # 06 — Margins at the plant input, actuator-gain robustness and the margin-aware design
#
# A verified-stable design is not yet a usable one: a real actuator has a gain error. This
# tutorial breaks the F-18 loop at the plant input (with the exact delay of the repetitive
# controller), reads the margins of three sets of gains, checks what they promise in the
# delay system itself, and shows the trade-off of the Riccati synthesis.
#
# * the paper's printed gains;
# * the default LMI design (`design_eid_mrc`, Theorem 3.1);
# * the Riccati design (`design_eid_mrc(..., synthesis="riccati")`: LQR state gain, fast
#   observer, same structure `u = Ko xo + Km xm - ye`), verified like the LMI design by the
#   delay-independent check and a mean-square certificate.
#
# Set `EIDMRC_QUICK=1` for a short run (the test suite does). Files go to `$EIDMRC_OUT` or
# a temporary folder.

# %%
import json
import os
import tempfile
from pathlib import Path

from eidmrc_toolbox.design import design_eid_mrc
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.loop_response import input_gain_loop, loop_shape
from eidmrc_toolbox.plots import plot_loop_gains, plot_sensitivities
from eidmrc_toolbox.spectrum import delay_independent_check_matrices, delay_spectrum_matrices

QUICK = os.environ.get("EIDMRC_QUICK") == "1"
OUT = Path(os.environ.get("EIDMRC_OUT") or tempfile.mkdtemp(prefix="eidmrc_06_"))
OUT.mkdir(parents=True, exist_ok=True)
ex = f18()

# %% [markdown]
# ## 1. Three sets of gains
#
# Both syntheses return a `DesignResult` whose verification report carries the margins
# (`res.margins`, from `loop_shape(...).margins()` on a grid chosen from the loop, reaching
# past its fastest mode). For the paper's gains we call `loop_shape` directly.

# %%
lmi = design_eid_mrc(ex.plant, ex.mrc, ex.eid)
ric = design_eid_mrc(ex.plant, ex.mrc, ex.eid, synthesis="riccati")
print(lmi)
print(ric)
paper_shape = loop_shape(ex.plant, ex.mrc, ex.eid, ex.paper_gains)
margins = {"paper": paper_shape.margins(), "LMI": lmi.margins, "Riccati": ric.margins}

# %%
assert lmi.success and ric.success
assert ric.verification.mean_square_certified and ric.verification.delay_independent
worst = max(margins["paper"]["disk_margin"], lmi.margins["disk_margin"])
assert ric.margins["disk_margin"] >= 1.0 > 100 * worst

# %% [markdown]
# ## 2. The margins side by side
#
# Disk margin `alpha` (a simultaneous gain and phase change in every channel within
# `(I + D/2)(I - D/2)^-1`, `||D|| < alpha`), per-channel gain / phase margins (the other
# channel closed), the smallest common input delay that destabilises, the bandwidth of `T`.

# %%
header = f"{'gains':8s} {'disk':>8s} {'at rad/s':>10s} {'GM ch0, ch1':>18s} {'PM deg':>14s}"
header += f" {'delay (s)':>10s} {'T bw':>9s}"
print(header)
for name, mg in margins.items():
    gm = ", ".join(f"{c['gain_margin']:.3g}" for c in mg["channels"])
    pm = ", ".join(f"{c['phase_margin_deg']:.3g}" for c in mg["channels"])
    print(
        f"{name:8s} {mg['disk_margin']:8.4f} {mg['disk_margin_frequency']:10.3g} {gm:>18s} "
        f"{pm:>14s} {mg['input_delay_margin_s']:10.2g} {mg['bandwidth_T']:9.2g}"
    )
(OUT / "margins.json").write_text(json.dumps(margins, indent=1, default=str), encoding="utf-8")

# %%
cplt = plot_sensitivities(loop_shape(ex.plant, ex.mrc, ex.eid, lmi.gains), title="LMI design")

# %%
ric_shape = loop_shape(ex.plant, ex.mrc, ex.eid, ric.gains)
cplt = plot_sensitivities(ric_shape, title="Riccati design")

# %%
cplt = plot_loop_gains(ric_shape)

# %% [markdown]
# The LQR return difference bounds `sigma_max(S) <= 1` for the state loop; with a fast
# observer the full loop keeps it to within a fraction of a percent.

# %%
assert ric_shape.peak_S < 1.01
assert margins["paper"]["peak_S"] > 100 and lmi.margins["peak_S"] > 100

# %% [markdown]
# ## 3. Actuator gains, checked in the delay system
#
# The margin is a sufficient condition; the real test is the delay system with the plant
# driven by `diag(k0, k1) u`. `input_gain_loop` builds it, the delay-independent check
# (stable for every period `P`) decides, and the rightmost roots at the actual period
# confirm one case.

# %%
ks = (0.5, 2.0) if QUICK else (0.5, 0.8, 1.25, 2.0)
grid = [(k0, k1) for k0 in ks for k1 in ks]
stable = {}
for name, g in (("paper", ex.paper_gains), ("LMI", lmi.gains), ("Riccati", ric.gains)):
    stable[name] = [
        bool(
            delay_independent_check_matrices(
                *input_gain_loop(ex.plant, ex.mrc, ex.eid, g, k)
            ).stable_for_all_delays
        )
        for k in grid
    ]
    print(f"{name:8s} stable for all delays at {sum(stable[name])} / {len(grid)} actuator gains")
A, Ad = input_gain_loop(ex.plant, ex.mrc, ex.eid, ric.gains, [2.0, 0.5])
abscissa = delay_spectrum_matrices(A, Ad, ex.mrc.period, count=4).abscissa
print("Riccati, k = (2, 0.5): rightmost root at the actual period", abscissa)

# %%
assert all(stable["Riccati"]) and abscissa < 0
assert not all(stable["LMI"]) and not all(stable["paper"])

# %% [markdown]
# ## 4. The trade-off
#
# The Riccati synthesis has two knobs: the bandwidth `wc` of the input weight
# `R = (sigma_min(B1) / wc)^2 I` and the observer speed `wo` (`A - L C = -wo I`). A lower
# `wc` lowers the loop's bandwidth but also its disk margin: the MRC and the EID (fixed here)
# are then no longer slow next to the state loop. Every point is verified.

# %%
bandwidths = (250.0, 1000.0) if QUICK else (250.0, 500.0, 1000.0, 2000.0)
rows = []
for wc in bandwidths:
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, synthesis="riccati", bandwidth=wc)
    mg = res.margins
    rows.append((wc, res.status, mg["disk_margin"], mg["input_delay_margin_s"], mg["bandwidth_T"]))
print(f"{'wc':>8s} {'status':>9s} {'disk':>7s} {'delay (s)':>10s} {'T bw':>9s}")
for wc, status, disk, delay, bw in rows:
    print(f"{wc:8.0f} {status:>9s} {disk:7.3f} {delay:10.2g} {bw:9.2g}")

# %%
assert all(r[1] == "verified" for r in rows)
disks = [r[2] for r in rows]
assert disks[-1] > disks[0]  # more bandwidth, more disk margin (for this plant and MRC)
assert all(r[4] > 1e5 for r in rows)  # ... and every one closes far above the MRC cutoffs

# %% [markdown]
# What remains: every design here closes the loop above 1e5 rad/s (the common input delay
# it tolerates is below a microsecond). A realistic actuator needs a bandwidth cap in the
# design, with the MRC cutoff and the EID filter retuned with it.
