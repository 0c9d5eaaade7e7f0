"""Synthesize an HZD gait, plot it, and walk it in MuJoCo: the pipeline from Python.

    target/venv/bin/python examples/walk_gait.py [--speed 0.5] [--out out/python]

Writes gait.png (the gait's joint angles over one step: the collocation samples and the Bezier
virtual constraints; its torques) and walk.png (MuJoCo's ground truth: base x and hip height, the
joint torques, and the push), and prints the gait's stability and the walk's summary. Run it from
the repository root (for models/amber3m.xml).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import amber  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--speed", type=float, default=0.5, help="walking speed, m/s")
    p.add_argument("--duration", type=float, default=10.0, help="walk in MuJoCo, s")
    p.add_argument("--push", type=float, default=30.0, help="forward push on the torso at 6 s for 0.5 s, N")
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/python"))
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    model = amber.Model.amber3m()

    # 1. The gait: the speed and its neighbours (the MPC's reference blends between them).
    speeds = sorted({round(max(0.1, a.speed - 0.1), 3), a.speed, round(a.speed + 0.1, 3)})
    try:
        library = amber.synthesize(speeds, model)
    except amber.SynthesisError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    gait = library.gait(a.speed)
    st = gait.stability
    print(f"gait {gait.speed} m/s: step {gait.step_length:.3f} m in {gait.step_duration:.3f} s, "
          f"peak torque {gait.peak_torque:.1f} N m, max |eig| (HZD) {st['hzd']['max_abs_eigenvalue']:.3f}")

    # 2. Its plot: joints over the step, samples and virtual constraints in the phase.
    s = gait.samples
    phase = np.linspace(0.0, 1.0, 200)
    y = np.array([gait.outputs_at(v)[0] for v in phase])
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for j, name in enumerate(model.joint_names):
        ax[0].plot(s["t"], s["x"][:, 3 + j], "o", ms=3, color=f"C{j}")
        ax[0].plot(phase * gait.step_duration, y[:, j], color=f"C{j}", label=name)
        ax[1].plot(s["t"], s["tau"][:, j], color=f"C{j}", label=name)
    ax[0].set(title=f"joint angles, {gait.speed} m/s (dots: collocation, lines: Bezier)", xlabel="t (s)", ylabel="rad")
    ax[1].set(title="joint torques", xlabel="t (s)", ylabel="N m")
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(a.out / "gait.png", dpi=120)

    # 3. Walk it: MPC + HZD reference in MuJoCo, lock-step, with a push.
    run = amber.run_mujoco(library, speed=a.speed, duration=a.duration, pushes=[(a.push, 6.0, 0.5)])
    sm, tr = run["summary"], run["traces"]
    print(f"walked {sm['distance_m']:.2f} m in {sm['duration_s']:.1f} s, peak torque {sm['peak_torque_nm']:.1f} N m, "
          f"MPC {sm['mpc_rate_hz']:.0f} Hz, lowest hip {sm['lowest_hip_m']:.3f} m, "
          f"{'fell' if sm['fell'] else 'no fall'}, faults {sm['faults'] or 'none'}")
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    ax[0].plot(tr["t"], tr["q"][:, 0])
    ax[0].set(ylabel="base x (m)", title=f"MuJoCo walk at {a.speed} m/s, push {a.push} N at 6 s")
    ax[1].plot(tr["t"], tr["q"][:, 1])
    ax[1].set(ylabel="hip height (m)")
    for j, name in enumerate(model.joint_names):
        ax[2].plot(tr["t"], tr["tau"][:, j], label=name, lw=0.8)
    ax[2].set(ylabel="torque (N m)", xlabel="t (s)")
    ax[2].legend(fontsize=8, ncol=4)
    for x in ax:
        x.axvspan(6.0, 6.5, color="0.9")
    fig.tight_layout()
    fig.savefig(a.out / "walk.png", dpi=120)
    print(f"wrote {a.out / 'gait.png'} and {a.out / 'walk.png'}")
    return 0 if not sm["fell"] else 3


if __name__ == "__main__":
    sys.exit(main())
