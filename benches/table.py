"""Print the benchmark results as one Markdown table.

    python benches/table.py target/criterion target/pybench.json [more.json ...] [BUILD=dir ...]

Every argument is a criterion directory or a pytest-benchmark JSON file (missing ones are
skipped); ``BUILD=dir`` labels the criterion results of another build of the core (e.g.
``x86-64-v3=target/x86-64-v3/criterion``), shown as their own rows. Reads criterion's
``<dir>/**/new/benchmark.json`` + ``estimates.json`` (median point estimate, ns; per sample =
median / the bench's ``Throughput::Elements``) and pytest-benchmark's JSON (median; per sample
= median / ``extra_info["elements"]``); streams per core = 1 ms / per sample, the budget's unit
(docs: DESIGN "Budgets"). Rows are grouped by operation; the ratio column divides per-sample
medians: a peer's time over the binding's (``numba / kinred_rs = 0.25×`` means numba takes a
quarter of kinred_rs's time), the Rust core's over the binding's, and another signal's over the
force signal's (core rows).
"""

import json
import os
import platform
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

#: Operation titles, in table order; sections not listed follow in name order.
SECTIONS = {
    "pd_zoh_whole/3dof_60k": "PD + ZOH, whole signal: flags + reconstruction (60 000 × 3)",
    "pd_zoh_flags/3dof_60k": "PD + ZOH, whole signal: flags only (60 000 × 3)",
    "pd_folp_whole/3dof_60k": "PD + FOLP, whole signal: flags + reconstruction (60 000 × 3)",
    "pd_folp_flags/3dof_60k": "PD + FOLP, whole signal: flags only (60 000 × 3)",
    "push_unchecked/3dof_60k_loop": "PD + ZOH, one push per sample, loop over 60 000 × 3",
    "push/single": "PD + ZOH, one push of one 3-DoF sample",
    "hpw_psnr/3dof_60k": "HPW-PSNR series, eq. 3.2–3.4 (60 000 × 3)",
    "lstm_streaming/2x64": "LSTM 2 × 64, streaming: one decision = one step, (h, c) carried (velocity)",
    "lstm_window/2x64_t100": "LSTM 2 × 64, window 100: one decision = 100 steps from a zero state (velocity)",
    "gbdt_single/fixture": "GBDT force, 3 × 1000 trees × 31 leaves: one sample, 3 axes",
    "gbdt_batch/fixture": "GBDT force, 3 × 1000 trees × 31 leaves: 10 000 samples, 3 axes (per sample)",
    "gbdt_single/shipped": "GBDT force, shipped model (3 × 100 trees): one sample, 3 axes",
    "gbdt_batch/shipped": "GBDT force, shipped model (3 × 100 trees): 10 000 samples, 3 axes (per sample)",
    "sae_roundtrip/single": "Stacked autoencoder 6-4-3-4-6, encode + decode: one sample",
    "sae_roundtrip/batch": "Stacked autoencoder 6-4-3-4-6, encode + decode: 60 000 samples (per sample)",
    "cluster_assign/single": "Nearest centroid, K = 7, 6-D: one sample",
    "cluster_assign/batch": "Nearest centroid, K = 7, 6-D: 60 000 samples (per sample)",
    "gbdt_batch_shuffled/fixture": "GBDT force, 3 × 1000 trees × 31 leaves: the 10 000 samples shuffled, 3 axes "
    "(per sample)",
    "packet_encode/3dof": "Packet, 3-DoF force: write (header, payload, CRC-32)",
    "packet_parse/3dof": "Packet, 3-DoF force: parse (checks, CRC-32)",
    "closed_loop/pd_zoh_60s": "Closed loop, PD + ZOH both ways, transparent channels: one tick (60 000 ticks)",
    "sessions_pd/100k": "100 000 PD + ZOH force sessions, one thread: one session tick (streams per core = "
    "sessions one core keeps at 1 kHz)",
    "sessions_lstm/2x64": "300 streaming LSTM 2 × 64 force sessions, one thread: one session tick",
    "sessions_lstm_window/2x64_t100": "8 window-mode LSTM 2 × 64 force sessions (timestep 100), one thread: "
    "one session tick",
    "lstm_batch/2x64_b8": "LSTM 2 × 64, streaming, 8 streams stepped together (`step_batch`): one stream's step",
    "lstm_batch/2x64_b16": "LSTM 2 × 64, streaming, 16 streams stepped together: one stream's step",
    "lstm_batch/2x64_b32": "LSTM 2 × 64, streaming, 32 streams stepped together: one stream's step",
    "lstm_batch/2x64_b64": "LSTM 2 × 64, streaming, 64 streams stepped together: one stream's step",
}

#: Criterion variants that name an evaluation rather than a forced instruction set.
EVALUATIONS = {"avx512": "AVX-512 kernels (the default on this CPU)", "portable": "portable walk forced",
               "portable (no AVX-512)": "portable walk (no AVX-512 here)"}

#: What each criterion group calls in kinred-core.
CORE_LABELS = {
    "pd_zoh_whole": "kinred-core `codec::run_deadband`",
    "pd_folp_whole": "kinred-core `codec::run_deadband`",
    "pd_zoh_flags": "kinred-core `DeadbandEncoder::encode_into`",
    "pd_folp_flags": "kinred-core `DeadbandEncoder::encode_into`",
    "push_unchecked": "kinred-core `DeadbandEncoder::push_unchecked`",
    "push": "kinred-core `DeadbandEncoder::push` (checked)",
    "hpw_psnr": "kinred-core `metrics::hpw_psnr`",
    "packet_encode": "kinred-core `packet::write_packet`",
    "packet_parse": "kinred-core `packet::read_packet`",
    "closed_loop": "kinred-core `teleop::run_loop`",
    "sessions_pd": "kinred-core `teleop::sessions::run_sessions`",
    "sessions_lstm": "kinred-core `teleop::sessions::run_sessions`",
    "sessions_lstm_window": "kinred-core `teleop::sessions::run_sessions`",
    "lstm_batch": "kinred-core `LstmNet::step_batch`",
    "lstm_streaming": "kinred-core `LstmEncoder::push_unchecked`, streaming",
    "lstm_window": "kinred-core `LstmEncoder::push_unchecked`, window (full)",
    "gbdt_single": "kinred-core `TreeEnsemble::predict_unchecked` × 3",
    "gbdt_batch": "kinred-core `TreeEnsemble::predict_into` × 3",
    "gbdt_batch_shuffled": "kinred-core `TreeEnsemble::predict_into` × 3",
}

#: criterion ids whose core label depends on the variant.
CORE_LABELS_BY_ID = {
    "sae_roundtrip/single": "kinred-core `Mlp::forward` × 2",
    "sae_roundtrip/batch": "kinred-core `Mlp::forward_into` × 2",
    "cluster_assign/single": "kinred-core `Codebook::assign_unchecked`",
    "cluster_assign/batch": "kinred-core `Codebook::assign_into`",
}

#: criterion (group, variant) whose section is not "group/variant".
SECTION_OF = {
    ("push_unchecked", "single"): "push/single",
    ("push", "single"): "push/single",
}

REFERENCE_SIGNAL = "force"
SIGNALS = ("force", "velocity", "position")


@dataclass
class Row:
    section: str
    impl: str
    short: str
    median_ns: float
    elements: Optional[int]
    reference: bool = False
    core: bool = False
    signal: Optional[str] = None
    #: criterion results of another build of the core (``BUILD=dir``), None for the default one
    build: Optional[str] = None

    @property
    def per_sample(self) -> Optional[float]:
        return self.median_ns / self.elements if self.elements else None


def criterion_rows(root: Path, build: Optional[str] = None) -> list[Row]:
    rows = []
    for bench in sorted(root.glob("**/new/benchmark.json")):
        meta = json.loads(bench.read_text())
        est = json.loads((bench.parent / "estimates.json").read_text())
        parts = meta["full_id"].split("/")
        group = parts[0]
        # group/signal/variant, group/variant, or group/variant/isa (the LSTM kernels per
        # instruction set: lstm_window/2x64_t100/avx2+fma)
        isa = None
        if len(parts) > 2 and parts[1] not in SIGNALS:
            signal, variant, isa = None, parts[1], "/".join(parts[2:])
        else:
            signal = parts[1] if len(parts) > 2 else None
            variant = "/".join(parts[2:]) if len(parts) > 2 else "/".join(parts[1:])
        thr = meta.get("throughput") or {}
        rows.append(
            Row(
                section=SECTION_OF.get((group, variant), f"{group}/{variant}"),
                impl=f"{CORE_LABELS_BY_ID.get(f'{group}/{variant}', CORE_LABELS.get(group, group))} "
                f"(Rust, criterion{f', {build}' if build else ''})"
                + (f", {signal}" if signal else "")
                + (f", {EVALUATIONS.get(isa, f'{isa} kernel forced')}" if isa else ""),
                short=("core" if signal in (None, REFERENCE_SIGNAL) else f"core {signal}")
                + (f" {build}" if build else "") + (f" {isa}" if isa else ""),
                median_ns=float(est["median"]["point_estimate"]),
                elements=thr.get("Elements"),
                core=True,
                signal=signal,
                build=build,
            )
        )
    return rows


def pytest_rows(data: dict) -> list[Row]:
    rows = []
    for b in data["benchmarks"]:
        x = b.get("extra_info", {})
        rows.append(
            Row(
                section=b.get("group") or b["name"],
                impl=x.get("impl", b["name"]),
                short=x.get("short", b["name"]),
                median_ns=b["stats"]["median"] * 1e9,
                elements=x.get("elements"),
                reference=bool(x.get("reference")),
            )
        )
    return rows


def fmt_time(ns: float) -> str:
    for unit, scale in (("s", 1e9), ("ms", 1e6), ("µs", 1e3)):
        if ns >= scale:
            return f"{ns / scale:.3g} {unit}"
    return f"{ns:.3g} ns"


def fmt_per_sample(ns: float) -> str:
    return f"{ns:.3g}" if ns < 1000 else f"{ns:.0f}"


def fmt_streams(ns: float) -> str:
    """Concurrent 1 kHz streams one core sustains: the 1 ms tick over the time per sample."""
    n = float(f"{1e6 / ns:.3g}")
    return f"{n:,.0f}" if n >= 100 else f"{n:.3g}"


def fmt_ratio(r: float) -> str:
    return f"{r:#.2g}×" if r < 10 else f"{r:.0f}×"


def ratio(row: Row, binding: Optional[Row], core_ref: Optional[Row]) -> str:
    if row is binding or (binding is None and row is core_ref):
        return "—"
    if row.per_sample is None:
        return ""
    if row.core and row.signal not in (None, REFERENCE_SIGNAL):
        ref = core_ref
    else:
        ref = binding or core_ref
    if ref is None or ref.per_sample is None:
        return ""
    return f"{row.short} / {ref.short} = {fmt_ratio(row.per_sample / ref.per_sample)}"


#: x86 flags (/proc/cpuinfo) the kernels choose by (crate::isa), in the order they are named.
ISA_FLAGS = (("avx2", "AVX2"), ("fma", "FMA"), ("avx512f", "AVX-512 F"), ("avx512bw", "AVX-512 BW"))


def instruction_sets(flags: set[str]) -> str:
    """What of AVX2, FMA and AVX-512 F/BW the CPU has, in words ("SSE2 only" when none)."""
    has = [name for flag, name in ISA_FLAGS if flag in flags]
    lacks = [name for flag, name in ISA_FLAGS if flag not in flags]
    if not has:
        return "SSE2 only (no AVX2, FMA or AVX-512)"
    return ", ".join(has) + (f" (no {', '.join(lacks)})" if lacks else "")


def machine() -> str:
    model, logical, cores = platform.processor() or platform.machine(), 0, set()
    phys = core = None
    flags: set[str] = set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = (s.strip() for s in line.partition(":"))
            if key == "model name":
                model = value
            elif key == "processor":
                logical += 1
            elif key == "physical id":
                phys = value
            elif key == "core id":
                core = value
                cores.add((phys, core))
            elif key == "flags" and not flags:
                flags = set(value.split())
    except OSError:
        pass
    logical = logical or os.cpu_count() or 0
    physical = len(cores) or logical
    isa = f"; {instruction_sets(flags)}" if platform.machine() == "x86_64" else ""
    return f"{model}, {physical} cores / {logical} logical CPUs{isa}; {platform.system()} {platform.release()}"


def table(rows: list[Row]) -> str:
    order = {name: i for i, name in enumerate(SECTIONS)}
    sections = sorted({r.section for r in rows}, key=lambda s: (order.get(s, len(order)), s))
    out = [
        "| operation | implementation | median per call | median per sample (ns) | 1 kHz streams per core | ratio |",
        "|---|---|---:|---:|---:|---|",
    ]
    for sec in sections:
        members = [r for r in rows if r.section == sec]
        binding = next((r for r in members if r.reference), None)
        core_ref = next(
            (r for r in members if r.core and r.build is None and r.signal in (None, REFERENCE_SIGNAL)), None
        )
        # core rows first (the default build first), then the binding, then its peers
        members.sort(key=lambda r: (not r.core, r.build is not None, not r.reference))
        title = SECTIONS.get(sec, sec)
        for i, r in enumerate(members):
            p = r.per_sample
            per, streams = (fmt_per_sample(p), fmt_streams(p)) if p else ("", "")
            out.append(
                f"| {title if i == 0 else ''} | {r.impl} | {fmt_time(r.median_ns)} | {per} | {streams} | "
                f"{ratio(r, binding, core_ref)} |"
            )
    return "\n".join(out)


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    rows: list[Row] = []
    runs: list[dict] = []
    for arg in argv[1:]:
        build, sep, path = arg.partition("=")
        p = Path(path if sep else arg)
        if p.is_dir():
            rows += criterion_rows(p, build if sep else None)
        elif p.is_file():
            runs.append(json.loads(p.read_text()))
            rows += pytest_rows(runs[-1])
    if not rows:
        print(f"no results in {' '.join(argv[1:])}", file=sys.stderr)
        return 1
    data = runs[0] if runs else {}
    when = data.get("datetime", "")[:10]
    py = data.get("machine_info", {}).get("python_version", platform.python_version())
    print(f"Machine: {machine()}; Python {py}" + (f"; run {when}" if when else "") + ".")
    sig = data.get("machine_info", {}).get("kinred", {})
    if sig:
        print(f"Signal: {sig.get('signal')} ({sig.get('simulator')}); kinred {sig.get('version')}.")
        if sig.get("instruction_set"):
            print(f"Kernels: `{sig['instruction_set']}` (what `Isa::detect` picks on this CPU; rows naming "
                  "another instruction set forced it).")
    print()
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
