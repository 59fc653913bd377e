"""A fixed-rate control loop for a lab: read the robots' states, compute every input with
`regiontrack.SwarmController`, send them, advance the estimates; paced by the wall clock.

    python examples/live_loop.py --simulated                 # the seed's 49 robots, simulated, 100 Hz
    python examples/live_loop.py --simulated --rate 50 --duration 10 --noise 0.01
    python examples/live_loop.py --simulated --swarm 10000 --rate 20

Without `--simulated` the loop talks to real robots through the two classes at the bottom,
`MotionCaptureSource` (where the states come from) and `CommandLink` (where the inputs go): fill in
their methods for your lab (see docs/live.md). With `--simulated`
the loop is closed through the plant the simulator uses (each robot's true mass, damping and
disturbance, integrated by RK4 while the input is held), so the same loop can be rehearsed off-line.

Every `--print-every` ticks it prints the tick's timing: read, command, send and update times, and how
late the tick started against its deadline; at the end a summary (mean and worst times, missed
deadlines).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import regiontrack as rt


class SimulatedRobots:
    """The simulator's plant as a state source and a command link: x' = v, v' = (tau - eta v - d(t)) / M
    with each robot's true mass M, damping eta and disturbance d(t) = a sin(w i t) (robot i = 1..N), tau
    held over each control period and integrated by `substeps` RK4 steps. The measurement adds Gaussian
    noise of std `noise` (m and m/s) to what the controller sees."""

    def __init__(self, scenario: rt.Scenario, period: float, substeps: int = 4, noise: float = 0.0, seed: int = 0):
        self.scenario = scenario
        self.x = scenario.positions.copy()
        self.v = scenario.velocities.copy()
        self.period, self.substeps, self.noise = period, substeps, noise
        self.tick = 0
        self.tau = np.zeros_like(self.x)
        self._number = np.arange(1, scenario.n_agents + 1)
        self._rng = np.random.default_rng(seed)

    def read(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(t, x, v) now: the simulated time of this tick and the measured states."""
        t = self.tick * self.period
        if self.noise == 0.0:
            return t, self.x, self.v
        return (t, self.x + self.noise * self._rng.standard_normal(self.x.shape),
                self.v + self.noise * self._rng.standard_normal(self.v.shape))

    def send(self, tau: np.ndarray) -> None:
        """Holds tau on the robots for one period, then advances the plant to the next tick."""
        self.tau[...] = tau
        sc, dt = self.scenario, self.period / self.substeps
        mass, damping = sc.mass[:, None], sc.damping[:, None]

        def acceleration(s: float, vel: np.ndarray) -> np.ndarray:
            d = sc.disturbance_amplitude * np.sin(sc.disturbance_frequency * self._number * s)
            return (self.tau - damping * vel - d[:, None]) / mass

        for m in range(self.substeps):
            t = self.tick * self.period + m * dt
            a1 = acceleration(t, self.v)
            v2 = self.v + 0.5 * dt * a1
            a2 = acceleration(t + 0.5 * dt, v2)
            v3 = self.v + 0.5 * dt * a2
            a3 = acceleration(t + 0.5 * dt, v3)
            v4 = self.v + dt * a3
            a4 = acceleration(t + dt, v4)
            self.x = self.x + dt / 6.0 * (self.v + 2 * v2 + 2 * v3 + v4)
            self.v = self.v + dt / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        self.tick += 1


class MotionCaptureSource:
    """Where real states come from. Fill in `read` for your motion-capture system: return the time of
    the measurement on the mission clock (seconds since the mission started, the clock the region's
    motion is keyed to), the positions (N, n) in metres in the scenario's frame and robot order, and the
    velocities (N, n) in m/s (the system's own estimate, or a filtered finite difference of positions).
    Keep it non-blocking: return the latest sample, do not wait for a new one."""

    def __init__(self, scenario: rt.Scenario):
        self.scenario = scenario

    def read(self) -> tuple[float, np.ndarray, np.ndarray]:
        raise NotImplementedError(
            "MotionCaptureSource.read: connect your motion-capture feed here (see docs/live.md), "
            "or run with --simulated")


class CommandLink:
    """Where the inputs go. Fill in `send` for your command link: tau (N, n) is the force each robot
    should apply (N), to hold until the next tick; convert it to what the robots take (e.g. an
    acceleration tau / M_hat, an attitude and thrust set-point, wheel speeds) and send it without
    blocking the loop."""

    def send(self, tau: np.ndarray) -> None:
        raise NotImplementedError("CommandLink.send: connect your command link here, or run with --simulated")


def run(ctrl: rt.SwarmController, source, link, rate: float, duration: float, print_every: int,
        pace: bool = True, out=sys.stdout) -> dict:
    """The fixed-rate loop: tick k starts at wall-clock time start + k / rate (or at once when `pace`
    is False); a tick that starts late is counted, not skipped. Returns the timing summary (seconds)."""
    period = 1.0 / rate
    ticks = int(round(duration * rate))
    tau = np.empty((ctrl.n_agents, ctrl.dim))
    parts = np.zeros((ticks, 4))  # read, command, send, update
    lateness = np.zeros(ticks)
    # Warm-up: the first command starts the thread pool and builds the neighbour list. A command
    # changes no estimate, so one on the current state costs nothing but time, before the clock starts.
    ctrl.command(*source.read(), out=tau)
    start = time.perf_counter()
    for k in range(ticks):
        deadline = start + k * period
        if pace:
            wait = deadline - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
        began = time.perf_counter()
        lateness[k] = began - deadline if pace else 0.0
        t, x, v = source.read()
        read = time.perf_counter()
        ctrl.command(t, x, v, out=tau)
        commanded = time.perf_counter()
        link.send(tau)
        sent = time.perf_counter()
        ctrl.update(period)
        updated = time.perf_counter()
        parts[k] = (read - began, commanded - read, sent - commanded, updated - sent)
        if print_every and k % print_every == 0:
            read_ms, command_ms, send_ms, update_ms = 1e3 * parts[k]
            print(f"tick {k:6d}  t = {t:8.3f} s  read {read_ms:7.3f} ms  command {command_ms:7.3f} ms  "
                  f"send {send_ms:7.3f} ms  update {update_ms:7.3f} ms  late {1e3 * lateness[k]:7.3f} ms  "
                  f"max |tau| {np.abs(tau).max():8.3f} N", file=out)
    busy = parts.sum(axis=1)
    return dict(ticks=ticks, mean_command=float(parts[:, 1].mean()), worst_command=float(parts[:, 1].max()),
                mean_busy=float(busy.mean()), worst_busy=float(busy.max()), worst_lateness=float(lateness.max()),
                missed=int(np.count_nonzero(busy > period)))


def main(argv: list | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--simulated", action="store_true", help="close the loop through the simulator's plant")
    parser.add_argument("--rate", type=float, default=100.0, help="control rate in Hz (default 100)")
    parser.add_argument("--duration", type=float, default=5.0, help="seconds to run (default 5)")
    parser.add_argument("--swarm", type=int, default=None, metavar="N",
                        help="rt.scenarios.swarm(N) instead of the seed's 49 robots")
    parser.add_argument("--noise", type=float, default=0.0, help="simulated measurement noise std (m, m/s)")
    parser.add_argument("--print-every", type=int, default=None, metavar="K",
                        help="print every K-th tick's timing (default: about once a second)")
    parser.add_argument("--no-pace", action="store_true", help="run the ticks back to back (simulated only)")
    args = parser.parse_args(argv)
    if args.rate <= 0 or args.duration < 0:
        parser.error("--rate must be > 0 and --duration >= 0")
    if args.no_pace and not args.simulated:
        parser.error("--no-pace only makes sense with --simulated")

    scenario = rt.scenarios.paper_2d() if args.swarm is None else rt.scenarios.swarm(args.swarm)
    ctrl = rt.SwarmController(scenario)
    if args.simulated:
        source = link = SimulatedRobots(scenario, 1.0 / args.rate, noise=args.noise)
    else:
        source, link = MotionCaptureSource(scenario), CommandLink()
    print_every = args.print_every if args.print_every is not None else max(1, int(round(args.rate)))
    print(f"{scenario.n_agents} robots at {args.rate:g} Hz for {args.duration:g} s"
          f"{' (simulated)' if args.simulated else ''}")
    try:
        summary = run(ctrl, source, link, args.rate, args.duration, print_every, pace=not args.no_pace)
    except NotImplementedError as exc:
        print(exc, file=sys.stderr)
        return 2
    print(f"{summary['ticks']} ticks: command {1e3 * summary['mean_command']:.3f} ms mean, "
          f"{1e3 * summary['worst_command']:.3f} ms worst; tick busy {1e3 * summary['mean_busy']:.3f} ms mean, "
          f"{1e3 * summary['worst_busy']:.3f} ms worst; worst start lateness {1e3 * summary['worst_lateness']:.3f} ms; "
          f"{summary['missed']} ticks over the period")
    if args.simulated:
        e = ctrl.estimates()
        print(f"mass_hat {e['theta_hat'][:, 0].min():.3f}..{e['theta_hat'][:, 0].max():.3f} kg, "
              f"beta_hat {e['beta_hat'].min():.3f}..{e['beta_hat'].max():.3f} N at t = {source.tick / args.rate:g} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
