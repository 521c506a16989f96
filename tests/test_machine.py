"""The machine line that every benchmark writes beside its figures."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _machine():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("machine", ROOT / "benchmarks" / "machine.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cpuinfo(family: int, flags: str, cores: int = 2) -> str:
    one = f"model name\t: AMD EPYC\ncpu family\t: {family}\nmodel\t\t: 2\nflags\t\t: fpu sse2 {flags}\n"
    return "".join(f"processor\t: {i}\n{one}\n" for i in range(cores))


def test_two_chips_of_one_name_are_told_apart() -> None:
    """A virtual machine names AVX2-only and AVX-512 BF16 chips alike "AMD EPYC"; their figures
    must not read as one machine's."""
    cpu_model = _machine().cpu_model
    assert cpu_model(_cpuinfo(26, "avx2 avx512f avx512_bf16")) == "AMD EPYC (family 26 model 2, avx512_bf16, 2 CPUs)"
    assert cpu_model(_cpuinfo(25, "avx2", cores=4)) == "AMD EPYC (family 25 model 2, no bf16, 4 CPUs)"
    assert "amx_bf16+avx512_bf16" in cpu_model(_cpuinfo(6, "amx_bf16 avx512_bf16"))
    assert cpu_model("")  # elsewhere: what the platform says
