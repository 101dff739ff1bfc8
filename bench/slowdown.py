"""A slower machine on demand (issue 24 section 2): take a share of every CPU away from the loop.

Usage as a tool:   .venv/bin/python bench/slowdown.py 1.5 -- COMMAND [ARGS...]
Usage in a bench:  with Slowdown(1.5): ...   (bench/pipeline.py --slowdown 1.5)

A machine ``factor`` times slower gives a program 1/factor of the CPU time per wall second
that this one gives. So one busy process per CPU, pinned to it, takes the rest: in every
``period_s`` (1 ms) it spins for (1 - 1/factor) of the period and sleeps to the period's
end. It runs under SCHED_FIFO at ``priority``, the loop's own (tripod-launch's default 10):
a real-time loop thread cannot preempt it and it cannot preempt one (same priority, first
in first out: whoever runs keeps the CPU until it blocks), and every normal-priority thread
(lock-step runs, DDS threads, the recorder's writer) yields to it. Averaged over a period
the loop gets 1/factor of each core; within a period it may wait up to (1 - 1/factor)
period for a burst to end, as on a loaded slower machine. Where SCHED_FIFO is not permitted
the busy processes run at normal priority and the share they take is smaller: the banner
says so and `calibrate` measures what was achieved.

Linux only (sched_setaffinity, SCHED_FIFO). The kernel's real-time throttling
(/proc/sys/kernel/sched_rt_runtime_us, 95 % by default) still leaves 5 % of each core to
normal threads.
"""
from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time

DEFAULT_PRIORITY = 10  # tripod-launch's SCHED_FIFO priority of the loop (--rt-priority auto)
PERIOD_S = 1e-3        # the granularity of the stolen time: half a 500 Hz control period


def _busy(cpu: int, busy_s: float, period_s: float, priority: int, ready, stop) -> None:
    """The body of one busy process: pinned to ``cpu``, busy ``busy_s`` in every
    ``period_s`` (period boundaries on the monotonic clock, so a late wake-up does not
    shift the share), until ``stop`` is set."""
    os.sched_setaffinity(0, {cpu})
    fifo = True
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        fifo = False
        with contextlib.suppress(PermissionError):
            os.nice(-20)
    ready.put((cpu, fifo))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops us (`stop`)
    clock = time.perf_counter
    t = clock()
    while not stop.is_set():
        end = t + busy_s
        while clock() < end:
            pass
        t += period_s
        now = clock()
        if t > now:
            time.sleep(t - now)
        else:  # fell behind (preempted): start the next period now, never a catch-up burst
            t = now


class Slowdown:
    """Context manager: while inside, the machine behaves ``factor`` times slower for
    everything else (module docstring). ``factor`` 1 does nothing."""

    def __init__(self, factor: float, *, priority: int = DEFAULT_PRIORITY,
                 period_s: float = PERIOD_S, cpus: list[int] | None = None):
        if not (factor >= 1.0 and factor < 100.0):
            raise ValueError(f"slowdown factor must be in [1, 100), got {factor!r}")
        if not 1 <= priority <= 99:
            raise ValueError(f"SCHED_FIFO priority must be in 1..99, got {priority!r}")
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        self.factor = float(factor)
        self.priority = int(priority)
        self.period_s = float(period_s)
        self.busy_s = self.period_s * (1.0 - 1.0 / self.factor)
        self.cpus = sorted(os.sched_getaffinity(0)) if cpus is None else list(cpus)
        self.fifo: bool | None = None  # known once started
        self._procs: list[mp.Process] = []
        self._ctx = mp.get_context("fork")
        self._stop = self._ctx.Event()

    @property
    def active(self) -> bool:
        return self.factor > 1.0

    def start(self) -> "Slowdown":
        if not self.active:
            return self
        ready = self._ctx.Queue()
        for cpu in self.cpus:
            p = self._ctx.Process(target=_busy, daemon=True, name=f"slowdown-cpu{cpu}",
                                  args=(cpu, self.busy_s, self.period_s, self.priority,
                                        ready, self._stop))
            p.start()
            self._procs.append(p)
        states = [ready.get(timeout=10.0) for _ in self._procs]
        self.fifo = all(fifo for _, fifo in states)
        return self

    def stop(self) -> None:
        self._stop.set()
        for p in self._procs:
            p.join(timeout=2.0)
            if p.is_alive():
                p.kill()
                p.join()
        self._procs = []

    def __enter__(self) -> "Slowdown":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def describe(self) -> str:
        if not self.active:
            return "no slowdown (1.0x)"
        how = (f"SCHED_FIFO {self.priority}" if self.fifo else
               "normal priority (SCHED_FIFO not permitted: less than the share is taken)")
        return (f"slowdown {self.factor:g}x: {len(self.cpus)} busy processes, one per CPU "
                f"{self.cpus}, {1e3 * self.busy_s:.3f} of every {1e3 * self.period_s:g} ms, "
                f"{how}")


def reference_work_s(repeats: int = 5, n: int = 200_000) -> float:
    """Wall seconds of a fixed CPU-bound Python loop (the median of ``repeats``): what a
    slowdown stretches. Run at normal priority, as the loop's lock-step runs are."""
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        x = 0
        for i in range(n):
            x += i * i
        walls.append(time.perf_counter() - t0)
    return sorted(walls)[len(walls) // 2]


def calibrate(factor: float, **kw) -> dict:
    """The achieved slowdown: `reference_work_s` without and with Slowdown(factor)."""
    base = reference_work_s()
    with Slowdown(factor, **kw) as s:
        slowed = reference_work_s()
        fifo = s.fifo
    return {"factor": factor, "base_s": base, "slowed_s": slowed,
            "achieved": slowed / base if base > 0 else float("nan"), "fifo": fifo}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    usage = "usage: bench/slowdown.py FACTOR [--priority N] -- COMMAND [ARGS...]"
    if "--" not in argv or not argv:
        print(usage, file=sys.stderr)
        return 2
    split = argv.index("--")
    opts, cmd = argv[:split], argv[split + 1:]
    try:
        factor = float(opts[0])
        priority = int(opts[opts.index("--priority") + 1]) if "--priority" in opts \
            else DEFAULT_PRIORITY
        slow = Slowdown(factor, priority=priority)
    except (ValueError, IndexError) as exc:
        print(f"{usage}\n{exc}", file=sys.stderr)
        return 2
    if not cmd:
        print(usage, file=sys.stderr)
        return 2
    with slow:
        print(f"[slowdown] {slow.describe()}", file=sys.stderr, flush=True)
        proc = subprocess.Popen(cmd)
        try:
            return proc.wait()
        except KeyboardInterrupt:
            proc.send_signal(signal.SIGINT)
            return proc.wait()


if __name__ == "__main__":
    raise SystemExit(main())
