# %% [markdown]
# # 05 — Design for your own plant: from a `control.StateSpace` to a simulated loop
#
# Start here with your own model. The plant below is three rooms in a row (temperatures
# `T1, T2, T3` above ambient, in K), heaters in rooms 1 and 3 (`P1, P3`, kW) and sensors in
# rooms 1 and 3 (`y1, y3`): three states, two inputs, two outputs. The goal is to track a
# periodic temperature schedule of period $P = 10$ s (a scaled daily cycle) at the sensors
# while slowly drifting heat losses act at the heaters. Replace `A, B, C`, the names and
# units with yours; everything downstream takes them from the system.
#
# Steps: the plant and its Bode plot; the repetitive controller's low-pass and the EID
# filter; the LMI design (Theorem 3.1); loop shape and margins with the exact delay; the
# controller as a control system; simulation with and without EID.
#
# Set `EIDMRC_QUICK=1` for a short run (the test suite does). Files go to `$EIDMRC_OUT` or
# a temporary folder.

# %%
import os
import tempfile
from pathlib import Path

import control
import numpy as np

from eidmrc_toolbox.controller import controller_system
from eidmrc_toolbox.design import design_eid_mrc
from eidmrc_toolbox.eid import EIDFilter
from eidmrc_toolbox.loop_response import loop_shape
from eidmrc_toolbox.mrc import MRC
from eidmrc_toolbox.plant import StochasticPlant
from eidmrc_toolbox.plots import (
    plot_control,
    plot_eid_filter,
    plot_loop_gains,
    plot_lowpass,
    plot_sensitivities,
    plot_tracking,
)
from eidmrc_toolbox.scenario import Scenario
from eidmrc_toolbox.signals import Constant, Ramp, Sinusoid, Stack
from eidmrc_toolbox.simulate import simulate

QUICK = os.environ.get("EIDMRC_QUICK") == "1"
OUT = Path(os.environ.get("EIDMRC_OUT") or tempfile.mkdtemp(prefix="eidmrc_05_"))
OUT.mkdir(parents=True, exist_ok=True)
T_FINAL = 30.0 if QUICK else 60.0
DT = 2e-3 if QUICK else 1e-3

# %% [markdown]
# ## 1. Your plant, as python-control knows it
#
# `D` must be zero (the plant (1) has no feedthrough). `StochasticPlant.from_ss` takes
# `A, B1 = B, C` and the signal names; add what python-control has no notion of: the
# multiplicative noise `AS x dw`, the disturbance matrix `B2` (default `B1`: the
# disturbance enters with the heaters) and units.

# %%
A = np.array([[-0.6, 0.3, 0.0], [0.3, -0.8, 0.3], [0.0, 0.3, -0.5]])
B = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.8]])
C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
sys = control.ss(
    A, B, C, 0, states=["T1", "T2", "T3"], inputs=["P1", "P3"], outputs=["y1", "y3"], name="rooms"
)
units = {"T1": "K", "T2": "K", "T3": "K", "P1": "kW", "P3": "kW", "y1": "K", "y3": "K"}
plant = StochasticPlant.from_ss(sys, AS=0.02 * np.eye(3), units=units)
print(plant.states, plant.inputs, plant.outputs)
print("controllable:", plant.is_controllable, "| observable:", plant.is_observable)
cplt = control.bode_plot(sys, omega=np.geomspace(1e-2, 1e2, 300), title="The rooms: Bode plot")

# %% [markdown]
# ## 2. Repetitive controller and EID filter
#
# The MRC's low-pass `Mrc = wm (sI + wm)^-1` sets the band in which the period-$P$
# harmonics are tracked; the EID filter `Fe` the band of the disturbance estimate.

# %%
P = 10.0
mrc = MRC(period=P, cutoff=[5.0, 5.0])
eid = EIDFilter.first_order([20.0, 20.0])
cplt = plot_lowpass(mrc)

# %%
cplt = plot_eid_filter(eid)

# %% [markdown]
# ## 3. Design (Theorem 3.1) and its verification
#
# `tracking="output"`: the error is `e = r - y`. The result holds the gains, the solver's
# report and an independent verification of the closed loop.

# %%
res = design_eid_mrc(plant, mrc, eid, tracking="output")
print("status:", res.status, "| stable for every delay:", res.verification.delay_independent)
res.gains  # noqa: B018 -- a table in a notebook

# %%
assert res.success and res.verification.delay_independent

# %% [markdown]
# ## 4. Loop shape and margins with the exact delay
#
# Sensitivity `S` and complementary sensitivity `T` at the plant input, the disk margin,
# and the loop-at-a-time gain and phase margins.

# %%
shape = loop_shape(plant, mrc, eid, res.gains, tracking="output")
print(f"disk margin {shape.disk_margin:.3g} ({shape.disk_phase_margin:.3g} deg)")
for i, ch in enumerate(shape.channels):
    print(
        f"{plant.inputs[i]}: gain margin {ch.gain_margin:.3g}, phase margin {ch.phase_margin:.3g}"
    )
cplt = plot_sensitivities(shape)

# %%
cplt = plot_loop_gains(shape)

# %%
assert shape.disk_margin > 0.5 and all(ch.phase_margin > 30.0 for ch in shape.channels)

# %% [markdown]
# ## 5. The controller as a control system
#
# The LTI part (with the delay cut at `xm -> xmd`) and the delay; `with_pade` closes the
# delay with a Padé approximant for time-domain use with `control.interconnect`.

# %%
ctrl = controller_system(plant, mrc, eid, res.gains, tracking="output")
print(ctrl)
print("controller poles (delay cut):", np.round(np.sort(ctrl.lti.poles().real), 3))

# %% [markdown]
# ## 6. Simulation: a periodic schedule with drifting losses, with and without EID

# %%
w0 = 2 * np.pi / P
scenario = Scenario(
    plant=plant,
    mrc=mrc,
    eid=eid,
    reference=Stack((Sinusoid(1.0, w0), Sinusoid(0.5, 2 * w0))),
    disturbance=Stack((Ramp(0.05, 10.0, 25.0), Constant(0.3))),
    t_final=T_FINAL,
    tracking="output",
    name="rooms",
)
runs = {
    "With EID": simulate(scenario, res.gains, eid=True, dt=DT, seed=5),
    "Without EID": simulate(scenario, res.gains, eid=False, dt=DT, seed=5),
}
runs["With EID"]

# %%
cplt = plot_tracking(runs)

# %%
cplt = plot_control(runs)

# %% [markdown]
# The result converts to python-control's `TimeResponseData`, so its own plots apply:

# %%
cplt = control.time_response_plot(runs["With EID"].to_time_response(), title="With EID, path 0")

# %%
late = (T_FINAL - P, np.inf)
rms = {k: r.rms(late)[0] for k, r in runs.items()}
print({k: np.round(v, 4) for k, v in rms.items()})
# EID removes most of the disturbance's effect; the loop tracks to a few hundredths of a K
assert np.all(rms["With EID"] < rms["Without EID"]) and rms["With EID"].max() < 0.05
