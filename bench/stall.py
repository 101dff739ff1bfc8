"""A stalled or crashed node never drops the robot (issue 25): the judged runs, once each.

Usage:
  .venv/bin/python bench/stall.py pause [--laws dhsmc ismc id] [--factors 0.25 1]
                                        [--pauses 0.1 0.5 2] [--at 1.6] [--write-results]
  .venv/bin/python bench/stall.py kill  [--laws dhsmc] [--nodes estimator_node controller_node]
                                        [--modes free lock] [--at 1.0] [--no-respawn]

``pause``: a recorded free run (``tripod-launch --free-run --real-time-factor F --record``)
whose controller process is stopped (SIGSTOP) at sim time ``--at`` for P seconds of wall
time, then continued (SIGCONT). ``kill``: a recorded run (free run at 0.25x or lock-step)
with ``--respawn`` whose estimator or controller is killed (SIGKILL) at sim time ``--at``.
Each run is judged from its recording alone (tripod_bringup.analysis, as ``tripod-analyze``):
kept_footing (CoM inside the support triangle, no foot slipping 3 mm), the CoM margin
(target > 50 mm) and the largest slip (target < 3 mm), and the simulator's last
/diagnostics in the recording (``command_timeouts``, ``drive_hold_s``); with the launcher's
exit code and its restart line. ``pause --write-results`` writes the 0.25x runs' figures, the
ones docs/contract_and_failures.md's pause table quotes, to docs/results/bench/stall_pause.json;
``kill --write-results`` the respawn table's to docs/results/bench/stall_kill.json.

Sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of its own.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/domains.py, bench/soak.py
import bench_results  # noqa: E402
from domains import bench_domain_id  # noqa: E402
from soak import Follower, node_pids  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
AFTER_S = 1.5  # sim seconds the run goes on after the controller is back (or restarted)
STARTUP_DEADLINE_S = 120.0
ACT_PRIORITY = 20  # SCHED_FIFO of the bench's stop and continue: above the loop's 10
_namespaces = (f"/stall_{os.getpid()}_{k}" for k in range(1_000_000))


def launch(args: list[str], record: Path, log: Path, namespace: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "tripod_bringup.launch.main", "--quiet", "--config-dir",
           str(CONFIG), "--namespace", namespace, "--discovery-wait", "0", "--record",
           str(record), *args]
    return subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT)


def judge(record: Path, until_s: float) -> dict:
    """The footing and the simulator's counters, from the recording alone; ``held_*``: the
    footing up to ``until_s`` (sim time of the SIGCONT or the restart: through the hold)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    import tripod_bringup.analysis.run_data as an
    from tripod_bringup.recording.mcap_file import open_recording
    from tripod_description import RobotModel, support_margin
    from tripod_msgs_py import conversions as conv
    from tripod_msgs_py import topics
    robot = RobotModel.load()
    run = an.load_file(record)
    m = an.compute_metrics(run, robot)
    a = an.run_arrays(run)
    upto = a.q[a.t <= until_s]
    margin = [support_margin(c, p) for c, p in zip(an.com_path(robot, upto),
                                                   an.contact_points(robot, upto))]
    sim = {}
    for msg in open_recording(record).select([topics.DIAGNOSTICS]):
        sim = conv.counters_from_msg(deserialize_message(msg.data, DiagnosticArray)).get(
            "tripod_sim", sim)
    return {"kept_footing": m["kept_footing"], "margin_mm": m["com_margin_min_mm"],
            "slip_mm": m["foot_slip_max_mm"], "duration_s": m["duration_s"],
            "held_margin_mm": 1e3 * min(margin),
            "held_slip_mm": 1e3 * an.foot_slip(robot, upto).max(),
            "command_timeouts": sim.get("command_timeouts", "-"),
            "drive_hold_s": sim.get("drive_hold_s", "-"),
            "late_commands": sim.get("late_commands", "-"),
            "lock_step_timeouts": sim.get("lock_step_timeouts", "-")}


def one_run(domain_id: int, out: Path, name: str, args: list[str], at_s: float, act) -> dict:
    """A recorded run; ``act(pids)`` at sim time ``at_s``; the launcher's exit and verdict."""
    ns = next(_namespaces)
    record, log = out / f"{name}.mcap", out / f"{name}.log"
    f = Follower(domain_id, ns)
    proc = launch(args, record, log, ns)
    try:
        if not f.spin(STARTUP_DEADLINE_S, lambda: f.t_s >= at_s or proc.poll() is not None):
            raise SystemExit(f"{name}: the run did not reach t = {at_s} s; see {log}")
        act(node_pids(proc.pid))
        f.spin(0.05)  # the clocks sent meanwhile: the sim time at the end of the act
        t_back = f.t_s
        code = proc.wait(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        f.close()
    text = log.read_text()
    restarts = [ln for ln in text.splitlines() if "restart" in ln]
    # the end of the drives' hold that began after the act (sim_node says it), else the
    # clock just after the act
    ends = [float(t) for t in re.findall(r"fresh command at t = (\S+) s: the drives' hold "
                                         r"ended", text) if float(t) > at_s]
    t_back = ends[0] if ends else t_back
    return {"exit": code, "restarts": restarts[-1] if restarts else "", "t_back": t_back,
            **judge(record, t_back)}


@contextlib.contextmanager
def above_the_loop(priority: int = ACT_PRIORITY):
    """This thread under SCHED_FIFO ``priority``, above the loop's (10), while in the block:
    at normal priority on a loaded machine a 0.5 s stop once lasted 5.4 s of wall time, the
    bench itself waiting for a CPU. Where that is not permitted, as it is (said once)."""
    try:
        old = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        print(f"bench/stall.py: the act runs at normal priority ({exc})", flush=True)
        yield
        return
    try:
        yield
    finally:
        os.sched_setscheduler(0, old[0], old[1])


def pause(opts, domain_id: int, out: Path) -> dict:
    """{(law, factor, pause s): one_run's result}, printed as they finish; ``stopped_s``
    the wall time the controller was stopped, measured."""
    results = {}
    print(f"{'law':<6} {'factor':>6} {'pause s':>7} {'exit':>4} {'footing':>7} "
          f"{'margin mm':>9} {'slip mm':>7} {'timeouts':>8} {'hold s':>7} {'late':>6}  "
          "stopped s  through the hold: margin mm, slip mm (to t s)")
    for law in opts.laws:
        for rtf in opts.factors:
            for p in opts.pauses:
                stopped: list[float] = []

                def act(pids, p=p, stopped=stopped):
                    pid = pids["controller_node"]
                    with above_the_loop():  # the pause lasts p, whatever else runs
                        t0 = time.monotonic()
                        os.kill(pid, signal.SIGSTOP)
                        time.sleep(p)
                        os.kill(pid, signal.SIGCONT)
                        stopped.append(time.monotonic() - t0)
                duration = opts.at + p * rtf + AFTER_S
                r = one_run(domain_id, out, f"pause_{law}_{rtf:g}_{p:g}",
                            ["--controller", law, "--free-run", "--real-time-factor", f"{rtf:g}",
                             "--duration", f"{duration:.3f}", *opts.extra], opts.at, act)
                print(f"{law:<6} {rtf:>6g} {p:>7g} {r['exit']:>4} {str(r['kept_footing']):>7} "
                      f"{r['margin_mm']:>9.1f} {r['slip_mm']:>7.2f} {r['command_timeouts']:>8} "
                      f"{r['drive_hold_s']:>7} {r['late_commands']:>6} {stopped[0]:>9.3f}  "
                      f"{r['held_margin_mm']:.1f}, "
                      f"{r['held_slip_mm']:.2f} (to {r['t_back']:.3f})", flush=True)
                results[law, rtf, p] = {**r, "stopped_s": stopped[0]}
    return results


DOC_FACTOR = 0.25  # the pause table of docs/contract_and_failures.md: the 0.25x runs


def pause_figures(results: dict) -> dict:
    """The pause table's figures: per law and pause P (key ``p0_5`` for 0.5 s) the footing
    ("kept" or "lost"), the CoM margin and the largest slip of the whole run and through the
    hold; per P the pause and the drives' hold in ms of sim time, the range over the laws."""
    out: dict = {}
    pauses = sorted({p for (_, f, p) in results if f == DOC_FACTOR})
    for p in pauses:
        name = f"p{p:g}".replace(".", "_")
        out[f"{name}.pause_s"] = p
        held = [r["drive_hold_s"] for (_, f, pp), r in results.items()
                if f == DOC_FACTOR and pp == p and isinstance(r["drive_hold_s"], (int, float))]
        if held:
            out[f"{name}.held_ms"] = [round(min(held) * 1e3), round(max(held) * 1e3)]
        for (law, f, pp), r in results.items():
            if f != DOC_FACTOR or pp != p:
                continue
            k = f"{law}.{name}"
            out[f"{k}.footing"] = "kept" if r["kept_footing"] else "lost"
            out[f"{k}.com_margin_mm"] = round(r["margin_mm"], 3)
            out[f"{k}.slip_mm"] = round(r["slip_mm"], 3)
            out[f"{k}.slip_m"] = round(r["slip_mm"] / 1e3, 4)
            out[f"{k}.hold_com_margin_mm"] = round(r["held_margin_mm"], 3)
            out[f"{k}.hold_slip_mm"] = round(r["held_slip_mm"], 3)
    return out


def pause_1x_figures(results: dict) -> dict:
    """The 1x runs' summary: runs kept of those run, per law and pause P the footing and the
    largest slip, the range of late periods and of the drives' hold (sim s)."""
    runs = {k: r for k, r in results.items() if k[1] == 1.0}
    out: dict = {"runs": len(runs), "kept": sum(bool(r["kept_footing"]) for r in runs.values())}
    late = [r["late_commands"] for r in runs.values() if isinstance(r["late_commands"], int)]
    if late:
        out["late_periods"] = [min(late), max(late)]
    for (law, _, p), r in runs.items():
        k = f"{law}." + f"p{p:g}".replace(".", "_")
        out[f"{k}.footing"] = "kept" if r["kept_footing"] else "lost"
        out[f"{k}.slip_mm"] = round(r["slip_mm"], 2)
        out[f"{k}.hold_slip_mm"] = round(r["held_slip_mm"], 2)
    return out


def kill(opts, domain_id: int, out: Path) -> dict:
    """{(law, mode, node): one_run's result}, printed as they finish."""
    results = {}
    print(f"{'law':<6} {'mode':<5} {'killed':<16} {'exit':>4} {'footing':>7} {'margin mm':>9} "
          f"{'slip mm':>7} {'timeouts':>8} {'hold s':>7}  restarts")
    for law in opts.laws:
        for mode in opts.modes:
            for node in opts.nodes:
                def act(pids, node=node):
                    os.kill(pids[node], signal.SIGKILL)
                run_args = ["--controller", law, "--duration", f"{opts.at + opts.after:.3f}"]
                run_args += ["--free-run", "--real-time-factor", "0.25"] if mode == "free" else []
                run_args += [] if opts.no_respawn else ["--respawn"]
                run_args += opts.extra
                r = one_run(domain_id, out, f"kill_{law}_{mode}_{node}", run_args, opts.at, act)
                print(f"{law:<6} {mode:<5} {node:<16} {r['exit']:>4} {str(r['kept_footing']):>7} "
                      f"{r['margin_mm']:>9.1f} {r['slip_mm']:>7.2f} {r['command_timeouts']:>8} "
                      f"{r['drive_hold_s']:>7}  {r['restarts']}", flush=True)
                results[law, mode, node] = r
    return results


def kill_figures(results: dict) -> dict:
    """docs/contract_and_failures.md's respawn table: per killed node and mode the runs kept
    of those run, the smallest CoM margin, the largest slip, the longest drives' hold, and
    whether every run completed (exit 0) with its restart counted."""
    out: dict = {}
    for node in sorted({n for (_, _, n) in results}):
        for mode in sorted({m for (_, m, _) in results}):
            rs = [r for (_, m, n), r in results.items() if (n, m) == (node, mode)]
            if not rs:
                continue
            k = f"{node.removesuffix('_node')}.{mode}"
            out[f"{k}.runs"] = len(rs)
            out[f"{k}.runs_kept"] = sum(bool(r["kept_footing"]) for r in rs)
            out[f"{k}.com_margin_min_mm"] = round(min(r["margin_mm"] for r in rs), 1)
            out[f"{k}.slip_max_mm"] = round(max(r["slip_mm"] for r in rs), 2)
            held = [r["drive_hold_s"] for r in rs if isinstance(r["drive_hold_s"], (int, float))]
            out[f"{k}.drives_held_max_s"] = round(max(held), 2) if held else 0.0
            out[f"{k}.completed"] = sum(r["exit"] == 0 and f"{node} 1" in r["restarts"]
                                        for r in rs)
    out["laws"] = sorted({law for (law, _, _) in results})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    p = sub.add_parser("pause", help="stop the controller process for a while (SIGSTOP)")
    p.add_argument("--laws", nargs="+", default=["dhsmc", "ismc", "id"])
    p.add_argument("--factors", nargs="+", type=float, default=[0.25, 1.0])
    p.add_argument("--pauses", nargs="+", type=float, default=[0.1, 0.5, 2.0],
                   help="wall seconds stopped")
    p.add_argument("--at", type=float, default=1.6, help="sim time of the stop")
    bench_results.add_flag(p)
    k = sub.add_parser("kill", help="kill a node (SIGKILL) in a run with --respawn")
    k.add_argument("--laws", nargs="+", default=["dhsmc"])
    k.add_argument("--nodes", nargs="+", default=["estimator_node", "controller_node"])
    k.add_argument("--modes", nargs="+", choices=("free", "lock"), default=["free", "lock"])
    k.add_argument("--at", type=float, default=1.0, help="sim time of the kill")
    k.add_argument("--after", type=float, default=2.0, help="sim seconds after the kill")
    k.add_argument("--no-respawn", action="store_true")
    bench_results.add_flag(k)
    for a in (p, k):
        a.add_argument("--domain-id", type=int, default=bench_domain_id())
        a.add_argument("--out", default=None, help="directory of the recordings and logs")
        a.add_argument("--command-timeout", type=float, default=None, metavar="S",
                       help="the drives' command_timeout_s (default: the simulator's)")
    opts = ap.parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(opts.domain_id)
    out = Path(opts.out) if opts.out else Path(tempfile.mkdtemp(prefix="tripod_stall_"))
    out.mkdir(parents=True, exist_ok=True)
    opts.extra = [] if opts.command_timeout is None else \
        ["--set", "sim_node", f"drives.command_timeout_s:={opts.command_timeout:g}"]
    print(f"tripod stall ({opts.what}): load average {os.getloadavg()[0]:.2f}, "
          f"ROS_DOMAIN_ID={opts.domain_id}, recordings in {out}", flush=True)
    if opts.what == "kill":
        results = kill(opts, domain_id=opts.domain_id, out=out)
        if opts.write_results:
            bench_results.write_results(
                "stall_kill", kill_figures(results),
                command=".venv/bin/python bench/stall.py kill --write-results --laws "
                f"{' '.join(opts.laws)}" + (" --no-respawn" if opts.no_respawn else ""),
                provenance=f"bench/stall.py kill: each run once, recorded, judged from the "
                f"recording alone; {'' if opts.no_respawn else 'with --respawn, '}the node "
                f"killed (SIGKILL) at t = {opts.at:g} s, {opts.after:g} s after it; free run "
                "at 0.25x and lock-step")
        return 0
    if opts.write_results and DOC_FACTOR not in opts.factors:
        ap.error(f"--write-results: the docs quote the {DOC_FACTOR:g}x runs (--factors)")
    results = pause(opts, domain_id=opts.domain_id, out=out)
    if opts.write_results and any(f == 1.0 for (_, f, _) in results):
        bench_results.write_results(
            "stall_pause_1x", pause_1x_figures(results),
            command=".venv/bin/python bench/stall.py pause --write-results --laws "
            f"{' '.join(opts.laws)} --factors {' '.join(f'{f:g}' for f in opts.factors)} "
            f"--pauses {' '.join(f'{p:g}' for p in opts.pauses)} --at {opts.at:g}",
            provenance="bench/stall.py pause: each run once, recorded, judged from the "
            "recording alone; the 1x runs; the controller stopped (SIGSTOP) at "
            f"t = {opts.at:g} s for P s of wall time", fill_docs=False)
    if opts.write_results:
        bench_results.write_results(
            "stall_pause", pause_figures(results),
            command=".venv/bin/python bench/stall.py pause --write-results --laws "
            f"{' '.join(opts.laws)} --factors {' '.join(f'{f:g}' for f in opts.factors)} "
            f"--pauses {' '.join(f'{p:g}' for p in opts.pauses)} --at {opts.at:g}",
            provenance=f"bench/stall.py pause: each run once, recorded, judged from the "
            f"recording alone; the {DOC_FACTOR:g}x runs; the controller stopped (SIGSTOP) at "
            f"t = {opts.at:g} s for P s of wall time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
