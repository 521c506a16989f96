"""The machine a benchmark ran on, as every figure is written down beside it."""

from __future__ import annotations

import os
import platform
from pathlib import Path

#: The instruction sets that decide whether bf16 is fast here (``suction_train.train.runtime``).
BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def cpu_model(cpuinfo: str | None = None) -> str:
    """The CPU's model name (``/proc/cpuinfo``) with its family, model, bf16 instructions and
    logical CPU count, or what the platform says elsewhere. A virtual machine may name its CPU only "AMD EPYC",
    which covers chips from AVX2-only (fp32 the fast path) to AVX-512 BF16: figures are comparable
    only where all of it agrees."""
    try:
        text = Path("/proc/cpuinfo").read_text() if cpuinfo is None else cpuinfo
    except OSError:
        text = ""
    fields: dict[str, str] = {}
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() not in fields:
            fields[key.strip()] = value.strip()
    name = fields.get("model name")
    if name is None:
        return platform.processor() or platform.machine() or "unknown CPU"
    flags = set(fields.get("flags", "").split())
    bf16 = "+".join(f for f in BF16_FLAGS if f in flags) or "no bf16"
    cores = text.count("processor\t:") or os.cpu_count() or 0
    family = f"family {fields['cpu family']} model {fields['model']}, " if "cpu family" in fields and "model" in fields else ""
    return f"{name} ({family}{bf16}, {cores} CPUs)"
