"""The feedback IS on the test route against scipy's stiff solvers on the same model.

Usage::

    python bench/bench_feedback_speed.py [--runs 5] [--methods LSODA BDF Radau] [--out bench/results]
                                         [--baseline /path/to/another/checkout]

What is measured
----------------
The paper's feedback IS (``simulate_feedback(TrainModel(load_train("br232_gondola"),
load_route("test")))``, K = 500, default settings: CVODES on the compiled model, loaded
from the cache) against ``scipy.integrate.solve_ivp`` with LSODA, BDF and Radau on the
same closed loop: the DAE CVODES gets (``integrate._build_loop``: the compiled right-hand
side without the guided bodies' yaw rows, which follow in closed form, and the control law
of Eq. (17) around it) and its Jacobian, called on NumPy arrays
(:func:`rail_ocp.model.numeric.call`, no ``DM`` conversions), the same tolerances, the same
step cap (none, with the guided yaw in closed form), the same 0.01 s output grid and a
terminal event at the finish. The model is
built once; the runs alternate round by round in one process, so that every method sees
the same machine load (the machine is shared: quote the ratios, not the seconds); the
load average is recorded before and after.

Accuracy: the steady speed and voltage on each of the five sections long enough for one
(``Solution.section_steady``) against the closed forms of ``rail_ocp.model.steady``
(``feedback_steady``), as ``tests/test_simulation.py`` checks them (1e-4 m/s, 1e-3 V).

The outputs along the run (``Solution.outputs``: forces, currents, positions, power at
each of the 6,038 samples; what every summary figure reads) are timed as well, by the
model's compiled library and interpreted, alternating.

CVODES's counters (steps, right-hand sides, Jacobians, linear-solver setups) of one run
are recorded too, and a table of ``rtol`` against time, work and accuracy (against the
closed forms and against a run at ``rtol`` 1e-10): the test route's ``rtol`` 1e-6 was
chosen from it. Results go to ``<out>/feedback_speed.json``. Issue #18's target: the
feedback IS in at most 0.05 s, measured as 0.19 s before it: ``--baseline`` times
another checkout (main before the issue) and this one in alternating processes, three
rounds, so that the speed-up can be read under any load.

Needs scipy (``pip install scipy``), which rail_ocp itself does not.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("RAIL_OCP_COMPILE", "wait")  # the library is compiled once, before timing

import casadi as ca
import numpy as np
import scipy
from _common import cpu_model, git_state  # bench/ is on sys.path when run as a script
from scipy.integrate import solve_ivp

import rail_ocp.simulate.integrate as integrate
from rail_ocp.model.numeric import call, call_along
from rail_ocp.model.solution import Solution
from rail_ocp.model.steady import feedback_steady
from rail_ocp.model.train_model import TrainModel
from rail_ocp.reference.profiles import Reference
from rail_ocp.scenario import load_route, load_train
from rail_ocp.simulate.integrate import FeedbackSettings, IntegratorSettings, resolved, simulate_feedback

TARGET_S = 0.05
GAIN_V_PER_MPS = 500.0
GRADIENT = 1.0 / 60.0
SECTION_GRADIENT = {"flat1": 0.0, "incline": GRADIENT, "flat2": 0.0, "descent": -GRADIENT, "flat3": 0.0}
HERE = Path(__file__).resolve().parent


class ScipyLoop:
    """The closed loop of ``simulate_feedback`` as ``f(t, x)`` and its Jacobian for solve_ivp:
    the DAE CVODES gets (``integrate._build_loop``: the guided bodies' yaw in closed form
    where the model allows it, the same states, the same step cap or none)."""

    def __init__(self, model: TrainModel) -> None:
        self.model = model
        self.settings = resolved(IntegratorSettings(), model, integrate.closed_form_yaw(model))
        fb = FeedbackSettings(gain_V_per_mps=GAIN_V_PER_MPS)
        reference = Reference(
            fb.reference,
            model.route,
            model.train.length_m,
            brake_deceleration_mps2=model.train.brake_deceleration_mps2,
        )
        t, gain = ca.SX.sym("t"), ca.SX.sym("K")
        voltage, brake = integrate.feedback_control(model, reference, fb, t, gain)
        ode_fn = integrate._ode_function(model, self.settings)  # the function CVODES gets
        guided = integrate._guided_yaw_functions(model, self.settings)
        self.loop = integrate._build_loop(
            model, (voltage, brake, gain, t, None), ode_fn, self.settings, guided
        )
        dae = self.loop.dae
        self.rhs = ca.Function("rhs", [dae["t"], dae["x"], dae["p"]], [dae["ode"]])
        self.jac = ca.Function(
            "rhs_jacobian", [dae["t"], dae["x"], dae["p"]], [ca.jacobian(dae["ode"], dae["x"])]
        )
        self.pvec = np.concatenate([model.p0, [GAIN_V_PER_MPS], [0.0]])  # p, the gain, t0
        self.compiled = (ode_fn if guided is None else guided[1]).class_name() == "External"
        self.guided = None if guided is None else guided[0]
        _, self.finish_m = integrate.finish_point(model)
        row = self.loop.finish_row
        self.finish_row = row if self.guided is None else row[self.guided.keep]
        self.finish_offset = self.loop.finish_offset
        self.max_step_s = self.loop.opts.get("max_step_size", np.inf)

    def solve(self, method: str) -> tuple[np.ndarray, np.ndarray, float]:
        """Times, the model's states and finish time with one of solve_ivp's methods."""
        rhs, jac, pvec, finish = self.rhs, self.jac, self.pvec, self.finish_m
        row, offset = self.finish_row, self.finish_offset

        def event(t: float, y: np.ndarray) -> float:
            return float(row @ y) + offset - finish

        event.terminal = True
        s = self.settings
        t_eval = s.dt_s * np.arange(0, round(s.t_max_s / s.dt_s) + 1)
        x0 = self.model.initial_state()
        res = solve_ivp(
            lambda t, y: call(rhs, [np.array([t]), y, pvec])[0].ravel(),
            (0.0, s.t_max_s),
            x0 if self.guided is None else self.guided.integrated(x0),
            method=method,
            t_eval=t_eval,
            jac=lambda t, y: call(jac, [np.array([t]), y, pvec])[0],
            events=event,
            rtol=s.rtol,
            atol=s.atol,
            max_step=self.max_step_s,
        )
        if res.status != 1:
            raise RuntimeError(f"solve_ivp {method} did not reach the finish: {res.message}")
        states = res.y
        if self.guided is not None:
            states = np.zeros((self.model.nx, res.y.shape[1]))
            states[self.guided.keep] = res.y
            states = self.loop.complete(states)  # the guided yaw rows, as a run fills them in
        return res.t, states, float(res.t_events[0][0])

    def solution(self, t: np.ndarray, x: np.ndarray, t_fin: float) -> Solution:
        u, b, _ = call_along(self.loop.along, [x, t], [np.array([GAIN_V_PER_MPS])])
        return Solution(self.model, "feedback", t, x, u, self.model.p0, None, t_fin, {}, brake_N=b)


def outputs_timing(model: TrainModel, sol: Solution, runs: int) -> dict[str, float]:
    """Medians of ``Solution.outputs`` along ``sol`` by the compiled library and by
    CasADi's interpreter, alternating, and the largest difference between the two."""
    n = sol.time_s.size
    along = [sol.states, np.asarray(sol.voltage_V).reshape(1, -1), np.zeros((1, n))]
    funs = {"compiled": model.ode_for_cvodes_compiled.extra("outputs"), "interpreted": model.outputs}
    if funs["compiled"] is None:
        return {}
    times: dict[str, list[float]] = {k: [] for k in funs}
    values = {}
    for _ in range(runs):
        for name, fun in funs.items():
            t0 = time.perf_counter()
            values[name] = call_along(fun, along, [sol.p])
            times[name].append(time.perf_counter() - t0)
    diff = max(
        float(np.abs(a - b).max()) for a, b in zip(values["compiled"], values["interpreted"], strict=True)
    )
    med = {k: statistics.median(v) for k, v in times.items()}
    return {
        "compiled_median_s": med["compiled"],
        "interpreted_median_s": med["interpreted"],
        "speed_up": med["interpreted"] / med["compiled"],
        "max_difference": diff,
    }


def steady_errors(sol: Solution) -> dict[str, float]:
    """Largest difference of the sections' steady speed and voltage from the closed forms."""
    train = sol.model.train
    dv = du = 0.0
    for steady in sol.section_steady():
        if steady is None or steady.section not in SECTION_GRADIENT:
            continue
        want = feedback_steady(train, GAIN_V_PER_MPS, 0.45, SECTION_GRADIENT[steady.section])
        dv = max(dv, abs(steady.speed_mps - want.speed_mps))
        du = max(du, abs(steady.voltage_V - want.voltage_V))
    return {"max_steady_speed_error_mps": dv, "max_steady_voltage_error_V": du}


def tolerance_table(model: TrainModel, runs: int) -> list[dict]:
    """Time, CVODES's work and accuracy of the feedback IS for each ``rtol`` (``atol`` at its
    default): against the closed forms, and against a run at ``rtol`` 1e-10, ``atol``
    1e-13 m (the largest speed, voltage and yaw differences on the output grid, and the
    journey time)."""
    tight = simulate_feedback(model, settings=IntegratorSettings(rtol=1e-10, atol=1e-13))
    yaw = model.slices().get("psi")
    choices = {rtol: IntegratorSettings(rtol=rtol) for rtol in (1e-7, 1e-6, 2e-6, 5e-6, 1e-5)}
    times: dict[float, list[float]] = {rtol: [] for rtol in choices}
    sols = {}
    for _ in range(runs):  # alternating, as the methods in main()
        for rtol, settings in choices.items():
            t0 = time.perf_counter()
            sols[rtol] = simulate_feedback(model, settings=settings)
            times[rtol].append(time.perf_counter() - t0)
    rows = []
    for rtol, settings in choices.items():
        sol = sols[rtol]
        n = min(sol.time_s.size, tight.time_s.size)
        row = {
            "rtol": rtol,
            "atol": resolved(settings, model).atol,
            "median_s": statistics.median(times[rtol]),
            **cvodes_counters(model, settings),
            **steady_errors(sol),
            "max_speed_difference_mps": float(np.abs(sol.speed_mps[:n] - tight.speed_mps[:n]).max()),
            "max_voltage_difference_V": float(np.abs(sol.voltage_V[:n] - tight.voltage_V[:n]).max()),
            "journey_time_difference_s": sol.journey_time_s - tight.journey_time_s,
        }
        if yaw is not None:
            row["max_yaw_difference_rad"] = float(np.abs(sol.states[yaw, :n] - tight.states[yaw, :n]).max())
        rows.append(row)
    return rows


def cvodes_counters(model: TrainModel, settings: IntegratorSettings | None = None) -> dict[str, int]:
    """CVODES's counters summed over the chunks of one feedback IS."""
    totals = {"nsteps": 0, "nfevals": 0, "nlinsetups": 0, "nniters": 0, "netfails": 0}
    plain = integrate._integrate

    def counting(integ: ca.Function, x0: np.ndarray, p: np.ndarray) -> np.ndarray:
        stats: dict = {}
        xf = call(integ, {integ.index_in("x0"): x0, integ.index_in("p"): p}, stats)
        for key in totals:
            totals[key] += int(stats[key])
        return xf[integ.index_out("xf")]

    integrate._integrate = counting
    try:
        simulate_feedback(model, settings=settings)
    finally:
        integrate._integrate = plain
    return totals


# One process's median of the feedback IS, model built, after a warm-up run.
CHILD = """
import json, os, statistics, sys, time
os.environ.setdefault("RAIL_OCP_COMPILE", "wait")
import rail_ocp
from rail_ocp.scenario import load_route, load_train
from rail_ocp.model.train_model import TrainModel
from rail_ocp.simulate.integrate import simulate_feedback
model = TrainModel(load_train("br232_gondola"), load_route("test"))
simulate_feedback(model)
wall, cpu = [], []
for _ in range(int(sys.argv[1])):
    t0, c0 = time.perf_counter(), time.process_time()
    simulate_feedback(model)
    wall.append(time.perf_counter() - t0)
    cpu.append(time.process_time() - c0)
print(json.dumps({"rail_ocp": rail_ocp.__file__, "median_s": statistics.median(wall),
                  "median_cpu_s": statistics.median(cpu)}))
"""


def against_checkout(baseline: Path, rounds: int, runs: int) -> dict:
    """This checkout's feedback IS against another one's (``--baseline``, e.g. main before
    issue #18), each in its own process, alternating round by round."""
    here = Path(integrate.__file__).resolve().parents[2]
    out: dict[str, list[dict]] = {"this": [], "baseline": []}
    for _ in range(rounds):
        for name, root in (("baseline", baseline), ("this", here)):
            env = {**os.environ, "PYTHONPATH": str(root)}
            # run in the checkout: "python -c" puts the working directory first on sys.path
            proc = subprocess.run(
                [sys.executable, "-c", CHILD, str(runs)],
                env=env, cwd=root, capture_output=True, text=True, check=True,
            )  # fmt: skip
            out[name].append(json.loads(proc.stdout.strip().splitlines()[-1]))
    med = {n: statistics.median(r["median_s"] for r in rs) for n, rs in out.items()}
    cpu = {n: statistics.median(r["median_cpu_s"] for r in rs) for n, rs in out.items()}
    return {
        "baseline": str(baseline),
        "rounds": out,
        "median_s": med,
        "median_cpu_s": cpu,
        "speed_up_wall": med["baseline"] / med["this"],
        "speed_up_cpu": cpu["baseline"] / cpu["this"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="timed rounds (each method once per round)")
    parser.add_argument("--methods", nargs="+", default=["LSODA", "BDF", "Radau"])
    parser.add_argument("--out", type=Path, default=HERE / "results", help="directory for the JSON")
    parser.add_argument(
        "--baseline", type=Path, help="another checkout to compare with, in alternating processes"
    )
    args = parser.parse_args()

    model = TrainModel(load_train("br232_gondola"), load_route("test"))
    loop = ScipyLoop(model)
    ours = simulate_feedback(model)  # warm-up: compiles or loads the library
    scipy_runs = {m: loop.solve(m) for m in args.methods}  # warm-up, and the accuracy
    load_before = os.getloadavg()
    times: dict[str, list[float]] = {"rail_ocp (CVODES)": [], **{m: [] for m in args.methods}}
    for _ in range(args.runs):
        t0 = time.perf_counter()
        simulate_feedback(model)
        times["rail_ocp (CVODES)"].append(time.perf_counter() - t0)
        for m in args.methods:
            t0 = time.perf_counter()
            loop.solve(m)
            times[m].append(time.perf_counter() - t0)
    load_after = os.getloadavg()

    ours_median = statistics.median(times["rail_ocp (CVODES)"])
    rows: dict[str, dict] = {}
    for name, ts in times.items():
        sol = ours if name == "rail_ocp (CVODES)" else loop.solution(*scipy_runs[name])
        rows[name] = {
            "median_s": statistics.median(ts),
            "min_s": min(ts),
            "runs_s": ts,
            "ratio_to_rail_ocp": statistics.median(ts) / ours_median,
            "journey_time_s": sol.journey_time_s,
            "samples": int(sol.time_s.size),
            **steady_errors(sol),
        }
    settings = resolved(IntegratorSettings(), model, integrate.closed_form_yaw(model))
    result = {
        "benchmark": "feedback IS on the test route (K = 500) against scipy solve_ivp on the same CasADi model",
        "runs": args.runs,
        "results": rows,
        "cvodes_counters": cvodes_counters(model),
        "outputs": outputs_timing(model, ours, args.runs),
        "tolerances": tolerance_table(model, args.runs),
        "against_baseline": against_checkout(args.baseline, 3, args.runs) if args.baseline else None,
        "compiled_model": loop.compiled,
        "settings": {
            "rtol": settings.rtol,
            "atol": settings.atol,
            "method": settings.method,
            "dt_s": settings.dt_s,
            "max_step_s": loop.max_step_s,
        },
        "target_s": TARGET_S,
        "meets_target": ours_median <= TARGET_S,
        "load_average_1_5_15min": {"before": load_before, "after": load_after, "cpus": os.cpu_count()},
        "cpu": cpu_model(),
        "python": sys.version.split()[0],
        "casadi": ca.__version__,
        "scipy": scipy.__version__,
        "platform": platform.platform(),
        "git": git_state(),
    }
    width = max(len(n) for n in rows)
    print(
        f"{'method':<{width}}  {'median [s]':>10}  {'min [s]':>8}  {'ratio':>6}  {'dv [m/s]':>9}  {'dV [V]':>9}"
    )
    for name, r in rows.items():
        print(
            f"{name:<{width}}  {r['median_s']:10.4f}  {r['min_s']:8.4f}  {r['ratio_to_rail_ocp']:6.1f}  "
            f"{r['max_steady_speed_error_mps']:9.2e}  {r['max_steady_voltage_error_V']:9.2e}"
        )
    print(f"load average before {load_before}, after {load_after}; CVODES: {result['cvodes_counters']}")
    if result["outputs"]:
        o = result["outputs"]
        print(f"Solution.outputs: compiled {o['compiled_median_s']:.4f} s, interpreted "
              f"{o['interpreted_median_s']:.4f} s ({o['speed_up']:.1f}x), max difference {o['max_difference']:.2g}")  # fmt: skip
    if result["against_baseline"]:
        b = result["against_baseline"]
        print(f"against {b['baseline']}: {b['median_s']} (wall), {b['median_cpu_s']} (CPU); "
              f"speed-up {b['speed_up_wall']:.2f} (wall), {b['speed_up_cpu']:.2f} (CPU)")  # fmt: skip
    for row in result["tolerances"]:
        print(", ".join(f"{k} {v:.3g}" for k, v in row.items()))
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "feedback_speed.json"
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
