"""Plant measurements: servo settling (to choose the dynamic defaults) and poses per second.

    python experiments/bench_plant.py            # both tables
    python experiments/bench_plant.py --quick    # small smoke run
    python experiments/bench_plant.py --scenarios nominal gravity soft_servo friction joint_limits

``--scenarios``: what each scenario's plant does to the joints of continuum9
(3 control points), in the numbers its YAML states: the static gravity sag
at home (largest joint deflection, tip displacement), and the response to a
step command of 0.02 rad on every joint from rest at home: the share of the
step done after one controller step, the controller steps until every joint
stays within 5% of the step, the overshoot, and the damping ratio estimated
from it (``-ln(os) / sqrt(pi^2 + ln(os)^2)``; 1 without overshoot).

Table 1: for position-servo gains ``kp``, joint damping and timestep, the
number of physics substeps after which a step command of 0.1 rad on every
joint of ``continuum9`` (from rest at q = 0 and from a random pose) stays
within 1e-3 rad (worst joint). One compiled function serves the whole grid:
the gains are fields of the (traced) MJX model.

Table 2: control-point poses per second (3 points) for the kinematic and
dynamic plants at several batch sizes: one ``actuate`` + ``observe`` per
episode per call, jit-compiled, median of repeats after compilation.
"""

from __future__ import annotations

import argparse
import time

import kmfjax  # noqa: F401  (sets the CPU XLA flags before JAX starts)
import jax
import jax.numpy as jnp
import numpy as np

from kmfjax.sim import robots
from kmfjax.sim.plant import PlantConfig, actuate, make_plant, observe, reset

SITES = ["link3_end", "link6_end", "link9_end"]


def settling_steps(errors: np.ndarray, tol: float) -> int:
    """First substep count after which every later error is below ``tol`` (-1: never)."""
    ok = errors < tol
    for i in range(len(ok)):
        if ok[i:].all():
            return i + 1
    return -1


def settling_table(horizon: int, quick: bool):
    robot = robots.make("continuum9", sites=SITES)
    base = make_plant(robot, PlantConfig(mode="dynamic", substeps=1))
    kps = [1e4, 1e5] if quick else [1e4, 3e4, 1e5, 3e5, 1e6]
    ratios = [1.0] if quick else [0.5, 1.0, 2.0, 4.0]  # damping = ratio * kp * timestep
    timesteps = [0.002] if quick else [0.001, 0.002]

    def run(model, q_start):
        plant = base.__class__(**{**base.__dict__, "model": model})
        s = reset(plant, q_start)
        target = s.command + 0.1
        s = actuate(plant, s, jnp.zeros_like(s.command))  # at rest, command = q_start

        def one(st, _):
            st = actuate(plant, st, jnp.zeros_like(st.command))
            return st, jnp.max(jnp.abs(st.data.qpos[plant.qpos_adr] - target))

        s = s.__class__(data=s.data.replace(ctrl=target.astype(s.data.ctrl.dtype)), command=target)
        _, err = jax.lax.scan(one, s, None, length=horizon)
        return err

    run = jax.jit(run)
    q_rand = jnp.asarray(np.random.default_rng(0).uniform(-0.6, 0.6, 9), jnp.float32)
    print("Servo settling of a 0.1 rad step on all 9 joints of continuum9 (Euler), substeps to stay within 1e-3 rad")
    print(f"{'timestep':>9}{'kp':>10}{'damping':>10}{'from q=0':>10}{'from rand':>10}{'max err':>10}")
    rows = []
    for dt in timesteps:
        for kp in kps:
            for ratio in ratios:
                damping = ratio * kp * dt
                m = base.model
                m = m.replace(
                    opt=m.opt.replace(timestep=jnp.asarray(dt, m.opt.timestep.dtype)),
                    actuator_gainprm=m.actuator_gainprm.at[:, 0].set(kp),
                    actuator_biasprm=m.actuator_biasprm.at[:, 1].set(-kp),
                    dof_damping=jnp.full_like(m.dof_damping, damping),
                )
                e0 = np.asarray(run(m, jnp.zeros(9, jnp.float32)))
                e1 = np.asarray(run(m, q_rand))
                s0, s1 = settling_steps(e0, 1e-3), settling_steps(e1, 1e-3)
                worst = max(np.nanmax(e0), np.nanmax(e1))
                rows.append((dt, kp, damping, s0, s1))
                fmt = lambda s: "never" if s < 0 else str(s)  # noqa: E731
                print(f"{dt:>9g}{kp:>10g}{damping:>10g}{fmt(s0):>10}{fmt(s1):>10}{worst:>10.2g}", flush=True)
    return rows


def throughput_table(batches, repeats: int):
    robot = robots.make("continuum9", sites=SITES)
    print(f"\nControl-point poses per second (3 points, continuum9, float32, {jax.default_backend()}):")
    print(f"{'mode':<22}" + "".join(f"{'b=' + str(b):>14}" for b in batches) + f"{'compile s':>11}")
    for mode, substeps in (("kinematic", 1), ("dynamic", 5)):
        plant = make_plant(robot, PlantConfig(mode=mode, substeps=substeps))

        @jax.jit
        def step(states, b):
            states = jax.vmap(lambda s, x: actuate(plant, s, x))(states, b)
            return states, jax.vmap(lambda s: observe(plant, s))(states)

        row = f"{mode + ' (x' + str(substeps) + ' substeps)' if mode == 'dynamic' else mode:<22}"
        compile_s = None
        for bsz in batches:
            states = jax.vmap(lambda q: reset(plant, q))(jnp.zeros((bsz, 9), jnp.float32))
            b = 0.01 * jnp.ones((bsz, 9), jnp.float32)
            t0 = time.perf_counter()
            jax.block_until_ready(step(states, b))
            if compile_s is None:
                compile_s = time.perf_counter() - t0
            ts = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(step(states, b))
                ts.append(time.perf_counter() - t0)
            row += f"{bsz * 3 / np.median(ts):>14,.0f}"
        print(row + f"{compile_s:>11.1f}", flush=True)


def scenario_table(names, settle_steps: int = 200, horizon: int = 40, step: float = 0.02):
    from kmfjax.app import experiment
    from kmfjax.app.cli import compose

    print(f"Scenario plants (continuum9, 3 points): gravity sag at home after {settle_steps} controller steps, and a "
          f"{step} rad step on every joint")
    print(f"{'scenario':<14}{'mode':<10}{'kp':>8}{'damping':>9}{'sub':>5}{'dt s':>7}{'sag rad':>9}{'tip mm':>8}"
          f"{'1st step':>9}{'settle':>7}{'overshoot':>10}{'zeta':>6}")
    rows = []
    for name in names:
        # "gravity+plant.kp=1e4+robot.link_mass=2": a scenario with overrides
        scenario, *more = name.split("+")
        cfg = compose(["experiment=robustness", f"scenario={scenario}", "episodes=1", "progress=false", *more])
        p = experiment.plan(cfg)
        c = experiment.cell_inputs(p, p.cells[0], jax.random.key(0))
        plant = c.plant
        home = jnp.asarray(c.robot.home, jnp.float32)

        tip_site = plant.site_ids[-1]

        @jax.jit
        def trajectory(s, amplitude):
            # One scan (one compilation): settle_steps of zero command, then one step command of
            # `amplitude` on every joint, then zero commands for the rest of the horizon.
            def one(st, a):
                st = actuate(plant, st, a * jnp.ones_like(st.command))
                return st, (st.data.qpos[plant.qpos_adr], st.data.site_xpos[tip_site])
            return jax.lax.scan(one, s, amplitude)[1]

        s0 = reset(plant, home)
        amplitude = np.zeros(settle_steps + horizon, np.float32)
        amplitude[settle_steps] = step
        qs, tips = (np.asarray(x) for x in trajectory(s0, jnp.asarray(amplitude)))
        q_rest = qs[settle_steps - 1]
        sag = float(np.max(np.abs(q_rest - np.asarray(home))))
        tip = float(np.linalg.norm(tips[settle_steps - 1] - np.asarray(s0.data.site_xpos[tip_site]))) * 1e3
        q = qs[settle_steps:] - q_rest[None]  # (horizon, m): the move of each joint
        frac = q / step
        first = float(np.min(frac[0]))
        ok = np.all(np.abs(frac - 1.0) <= 0.05, axis=1)
        settle_at = next((i + 1 for i in range(horizon) if ok[i:].all()), -1)
        over = float(max(np.max(frac) - 1.0, 0.0))
        zeta = 1.0 if over <= 1e-3 else float(-np.log(over) / np.sqrt(np.pi**2 + np.log(over) ** 2))
        pc = p.plant
        dt = float(plant.model.opt.timestep) * int(plant.substeps)
        kp = float(plant.model.actuator_gainprm[0, 0]) if pc.mode != "kinematic" else float("nan")
        damping = float(plant.model.dof_damping[0])
        rows.append({"scenario": name, "kp": kp, "damping": damping, "substeps": int(plant.substeps), "dt": dt, "sag_rad": sag, "tip_mm": tip, "first_step": first, "settle_steps": settle_at,
                     "overshoot": over, "zeta": zeta})
        print(f"{name:<14.14}{pc.mode:<10}{kp:>8.3g}{damping:>9.3g}{int(plant.substeps):>5}{dt:>7.3f}{sag:>9.2g}{tip:>8.2f}"
              f"{first:>9.2f}{settle_at:>7}{over:>10.2f}{zeta:>6.2f}", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--horizon", type=int, default=30)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip-settling", action="store_true")
    ap.add_argument("--scenarios", nargs="+", help="only the scenario table, for these scenarios")
    args = ap.parse_args(argv)
    if args.scenarios:
        scenario_table(args.scenarios)
        return
    if args.quick:
        args.batches, args.repeats, args.horizon = [1, 8], 2, 10
    if not args.skip_settling:
        settling_table(args.horizon, args.quick)
    throughput_table(args.batches, args.repeats)


if __name__ == "__main__":
    main()
