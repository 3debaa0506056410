"""The 1 kHz tail of the UDP ends (issue 18): both ends as processes over loopback, the emulator
adding a delay and loss each way, and a markdown table of each end's tick lateness and work time.

    python benches/udp_tail.py --seconds 600                       # the default sleep
    python benches/udp_tail.py --seconds 60 --label spin -- --spin-us 200
    python benches/udp_tail.py --seconds 60 --label realtime -- --realtime=require

Arguments after ``--`` go to both ends (``kinred serve-top`` and ``kinred run-op``); ``--out``
keeps both JSON reports. Run it alone on the machine (under the benchmark lock): the tail is
what everything else on the cores does to the loop.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any


def steal_s() -> float:
    """CPU time the hypervisor took from this virtual machine so far, summed over its CPUs, s
    (0 where /proc/stat has no steal column)."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0
    except OSError:
        return 0.0


def run(seconds: float, delay_ms: float, loss: float, extra: list[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    cli = [sys.executable, "-m", "kinred_rs.cli"]
    channel = ["--delay-ms", str(delay_ms), "--loss", str(loss)]
    top = subprocess.Popen([*cli, "serve-top", "--port", "0", "--json", "--channel-seed", "1", *channel, *extra],
                           stdout=subprocess.PIPE, text=True)
    assert top.stdout is not None
    first = top.stdout.readline()
    if "listening on" not in first:
        sys.exit(f"udp_tail: serve-top did not start: {first!r}")
    op = subprocess.run([*cli, "run-op", "--connect", first.split()[-1], "--seconds", str(seconds), "--json",
                         "--channel-seed", "2", *channel, *extra], stdout=subprocess.PIPE, text=True)
    out, _ = top.communicate(timeout=seconds + 60)
    if op.returncode or top.returncode:
        sys.exit(f"udp_tail: run-op exited {op.returncode}, serve-top {top.returncode}")
    return json.loads(op.stdout), json.loads(out.strip().splitlines()[-1])


def rows(label: str, op: dict[str, Any], top: dict[str, Any]) -> list[str]:
    out = []
    for end, r in (("OP", op), ("TOP", top)):
        t, rt = r["tail"], r["realtime"]
        how = f"spin {r['spin_us']:g} µs" if r["spin_us"] else "sleep"
        if rt["fifo_priority"] is not None:
            how += f", FIFO {rt['fifo_priority']}"
        if rt["memory_locked"]:
            how += ", mlockall"
        late, work = t["lateness_us"], t["work_us"]
        cells = [label, end, how, f"{late['count']}",
                 *(f"{late[k]}" for k in ("p50", "p99", "p99_9", "max")),
                 *(f"{work[k]}" for k in ("p50", "p99", "p99_9", "max")),
                 f"{t['overruns']}", f"{t['work_overruns']}"]
        out.append("| " + " | ".join(cells) + " |")
    return out


HEADER = ("| run | end | pacing | ticks | late p50 | late p99 | late p99.9 | late max | work p50 | work p99 | "
          "work p99.9 | work max | overruns | work > period |\n|" + "---|" * 14)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--delay-ms", type=float, default=20.0)
    p.add_argument("--loss", type=float, default=0.05)
    p.add_argument("--label", default="sleep")
    p.add_argument("--out", type=Path, help="directory for the two JSON reports")
    p.add_argument("extra", nargs="*", help="after --: options for both ends")
    a = p.parse_args()
    load, steal = os.getloadavg()[0], steal_s()
    op, top = run(a.seconds, a.delay_ms, a.loss, a.extra)
    steal, load_after = steal_s() - steal, os.getloadavg()[0]
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
        for end, r in (("op", op), ("top", top)):
            (a.out / f"{a.label}-{end}.json").write_text(json.dumps(r))
    print(HEADER)
    print("\n".join(rows(a.label, op, top)))
    print(f"\n(times in µs; {a.seconds:g} s, {a.delay_ms:g} ms delay and {100 * a.loss:g} % loss each way; "
          f"1-min load {load:.2f} before, {load_after:.2f} after; hypervisor steal {steal:.2f} CPU-s during the run)")


if __name__ == "__main__":
    main()
