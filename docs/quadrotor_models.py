"""The two quadrotor models side by side: ``docs/quadrotor-models.png`` (issue 11, item 4).

Run from the repository root::

    .venv/bin/python docs/quadrotor_models.py [-o docs/quadrotor-models.png]

It uses the public pipeline for ch4-ex2 (``load_scenario`` with ``--set``-style overrides, ``design``,
``simulate``, ``evaluate``; the scenario's seed makes it reproducible bit for bit) and the cascade
controller directly for a manoeuvre of growing amplitude.  Panels:

(a) the combined tilt ``max_i tilt_i`` (the thrust axis from the vertical, the recorded ``tilt``) over
    the followers of ch4-ex2, both models, around the protocol start at 7 s (the only time the tilt
    limit is reached), with the limit 0.6 rad and the cone ``max_tilt - tilt_margin`` of the thrust
    direction;
(b) ``max_i |p_i^rigid - p_i^thesis|`` over the whole run of ch4-ex2;
(c) the largest position difference of the two models under one cascade and one manoeuvre
    (virtual accelerations ``(a, 0.7 a)`` for 1 s, then the opposite for 1 s), against the
    manoeuvre's peak tilt: third order at small angles, 0.11 m at 0.51 rad (the largest manoeuvre is
    clipped to the tilt cone).

The numbers it prints are the ones quoted in the README.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import formationkit as fk
from formationkit.controllers.quadrotor_cascade import CascadeController, GuidanceMode
from formationkit.dynamics.quadrotor import Quadrotor, QuadrotorParams, RigidBodyQuadrotor

MODELS = ("thesis", "rigid-body")
AMPLITUDES = (0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)


def run_ch4_ex2(model: str):
    """``(dataset, summary)`` of ch4-ex2 flown by ``model``."""
    plan = fk.design(fk.load_scenario("ch4-ex2", [f"agents.quadrotor.model={model}"]))
    trajectory = fk.simulate(plan)
    return trajectory.dataset, fk.evaluate(trajectory, plan.scenario.metrics).summary


def manoeuvre(model_class, a: float, T: float = 3.0, dt: float = 0.005):
    """Positions ``(steps, 3)`` and peak tilt [rad] of one vehicle of ``model_class`` in the manoeuvre (c)."""
    c = CascadeController(model_class(QuadrotorParams()), mode=GuidanceMode.ACCELERATION)
    x0 = np.zeros((12, 1))
    x0[2] = 5.0
    X = c.initial_joint_state(x0)

    def f(t, s):
        u = a if t < 1.0 else -a if t < 2.0 else 0.0
        return c.closed_loop_derivative(t, s, np.array([[u], [0.7 * u], [5.0], [0.0]]))

    positions, tilt = [], 0.0
    for k in range(round(T / dt)):
        t = k * dt
        k1 = f(t, X)
        k2 = f(t + dt / 2, X + dt / 2 * k1)
        k3 = f(t + dt / 2, X + dt / 2 * k2)
        k4 = f(t + dt, X + dt * k3)
        X = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        e = c.quadrotor.euler_state(X[:c.quadrotor.n])
        positions.append(e[0:3, 0].copy())
        tilt = max(tilt, float(np.abs(e[6:8, 0]).max()))
    return np.array(positions), tilt


def main(output: Path) -> None:
    runs = {m: run_ch4_ex2(m) for m in MODELS}
    ds = {m: runs[m][0] for m in MODELS}
    t = ds["thesis"]["time"].values
    for m in MODELS:
        s = runs[m][1]
        print(f"ch4-ex2 {m:10s}: final x-y error {s['output_error_final_max']:.4f} m, peak roll or pitch "
              f"{s['peak_tilt_rad']:.4f} rad, combined tilt {s['peak_combined_tilt_rad']:.4f} rad, "
              f"rotor saturation {s['rotor_saturation_time']:.4f} s")
    dpos = np.linalg.norm(ds["rigid-body"]["position"].values[:, 1:] - ds["thesis"]["position"].values[:, 1:], axis=-1)
    dmax = dpos.max(axis=1)
    print(f"ch4-ex2 position difference: max {dmax.max():.4f} m at t = {t[dmax.argmax()]:.2f} s, "
          f"final {dmax[-1]:.4f} m")

    sweep = []
    for a in AMPLITUDES:
        p_th, tilt_th = manoeuvre(Quadrotor, a)
        p_rb, tilt_rb = manoeuvre(RigidBodyQuadrotor, a)
        sweep.append((max(tilt_th, tilt_rb), float(np.abs(p_th - p_rb).max())))
        print(f"manoeuvre a = {a:4.2f} m/s^2: peak tilt {sweep[-1][0]:.3f} rad, position difference "
              f"{sweep[-1][1]:.2e} m")
    sweep = np.array(sweep)

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    ax = axes[0]
    window = (t >= 6.5) & (t <= 10.0)
    for m, style in zip(MODELS, ("-", "--")):
        tilt = ds[m]["tilt"].values[:, 1:].max(axis=1)
        ax.plot(t[window], tilt[window], style, label=f"{m} (peak {runs[m][1]['peak_combined_tilt_rad']:.4f} rad)")
    c = CascadeController()
    ax.axhline(c.max_tilt, color="k", lw=0.8, label=f"max_tilt = {c.max_tilt} rad")
    ax.axhline(c.reference_tilt, color="k", lw=0.8, ls=":", label=f"reference bound {c.reference_tilt:.2f} rad")
    ax.set(xlabel="t [s]", ylabel="max over followers of the combined tilt [rad]",
           title="(a) ch4-ex2: tilt at the protocol start")
    ax.legend(fontsize=8, loc="lower center")
    ax = axes[1]
    ax.semilogy(t[1:], np.maximum(dmax[1:], 1e-9))
    ax.set(xlabel="t [s]", ylabel="max_i |p_i(rigid body) - p_i(thesis)| [m]",
           title="(b) ch4-ex2: position difference of the models")
    ax.grid(True, which="both", alpha=0.3)
    ax = axes[2]
    ax.loglog(sweep[:, 0], sweep[:, 1], "o-", label="cascade manoeuvre, both models")
    ref = sweep[1, 1] * (sweep[:, 0] / sweep[1, 0]) ** 3
    ax.loglog(sweep[:, 0], ref, "k:", label="slope 3")
    ax.set(xlabel="peak tilt of the manoeuvre [rad]", ylabel="max position difference [m]",
           title="(c) thesis (2.9) vs rigid body (2.6)-(2.7)")
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output, dpi=110)
    print(f"wrote {output}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=Path(__file__).resolve().parent / "quadrotor-models.png")
    main(parser.parse_args().output)
