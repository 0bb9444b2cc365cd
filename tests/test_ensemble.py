"""Progress of long runs: rate and ETA, in place on a terminal, a few lines elsewhere."""

import io
from concurrent.futures import ThreadPoolExecutor

from eidmrc_toolbox.ensemble import StderrProgress
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.simulate import simulate_ensemble


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_rate_and_eta_follow_from_the_elapsed_time():
    clock, buf = Clock(), io.StringIO()
    bar = StderrProgress(width=4, stream=buf, total=200, interactive=True, clock=clock)
    clock.t = 4.0
    bar(0.25)  # 50 paths in 4 s: 12.5 paths/s, 150 paths left: 12 s
    assert buf.getvalue() == "\r[#   ]  25% 12.5 paths/s, 4.0 s elapsed, ETA 12.0 s"
    clock.t = 4.1
    bar(0.3)  # within the redraw interval: nothing
    assert buf.getvalue().count("\r") == 1
    clock.t = 16.0
    bar(1.0)
    assert buf.getvalue().endswith("\r[####] 100% 12.5 paths/s, 16.0 s\n")


def test_not_a_terminal_gets_one_line_per_quarter():
    clock, buf = Clock(), io.StringIO()
    bar = StderrProgress(width=4, stream=buf, clock=clock)  # StringIO is not a tty
    for i in range(1, 101):
        clock.t = i / 10
        bar(i / 100)
    lines = buf.getvalue().splitlines()
    assert [line[:11] for line in lines] == [
        "[#   ]  25%",
        "[##  ]  50%",
        "[### ]  75%",
        "[####] 100%",
    ]
    assert "\r" not in buf.getvalue()


def test_ensemble_progress_reaches_the_end_on_an_executor(capsys):
    ex = f18(t_final=0.05)
    seen = []
    with ThreadPoolExecutor(2) as pool:
        simulate_ensemble(
            ex,
            ex.paper_gains,
            dt=1e-3,
            n_paths=4,
            chunk_size=1,
            executor=pool,
            progress=seen.append,
        )
    assert seen == [0.25, 0.5, 0.75, 1.0]  # one tick per finished block of paths
    simulate_ensemble(ex, ex.paper_gains, dt=1e-3, n_paths=3, progress=True)
    err = capsys.readouterr().err
    assert err.count("\n") <= 4 and "100%" in err and "paths/s" in err
