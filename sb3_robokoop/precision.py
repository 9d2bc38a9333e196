"""Which precision a run uses: bfloat16 autocast only where the hardware runs it natively.

bf16 halves the memory traffic of the encoder's convolutions and runs them on the CPU's
bf16 units (AVX512_BF16, AMX) or a GPU's tensor cores. Without such units oneDNN emulates
bf16 and a gradient step is several times slower than in fp32 (docs/performance.md), so
``bf16="auto"`` decides from what the processor reports, not from a timing.
``torch.ops.mkldnn._is_mkldnn_bf16_supported()`` is not the signal: it is True wherever
oneDNN can emulate bf16.
"""

from __future__ import annotations

import torch as th

#: x86 CPU flags (as /proc/cpuinfo spells them) that mean native bf16 arithmetic.
NATIVE_BF16_CPU_FLAGS = ("avx512_bf16", "amx_bf16")


def check_bf16_setting(setting: object) -> bool | str:
    """The ``bf16`` argument, refused unless ``True``, ``False`` or ``"auto"``.

    :param setting: the value given for ``bf16``.
    """
    if not (isinstance(setting, bool) or setting == "auto"):
        raise ValueError(f"bf16 must be True, False or 'auto', got {setting!r}")
    return setting


def _cpuinfo_field(name: str, path: str) -> str | None:
    """The value of the first ``name : value`` line of ``/proc/cpuinfo`` (None where there is no such file or line)."""
    try:
        with open(path) as f:
            for line in f:
                key, colon, value = line.partition(":")
                if colon and key.strip() == name:
                    return value.strip()
    except OSError:
        pass
    return None


def cpu_flags(path: str = "/proc/cpuinfo") -> set[str]:
    """The flags of the first processor in ``/proc/cpuinfo`` (empty where there is no such file).

    :param path: the cpuinfo file to read.
    """
    return set((_cpuinfo_field("flags", path) or "").split())


def cpu_model_name(path: str = "/proc/cpuinfo") -> str:
    """The processor's model name as /proc/cpuinfo gives it, with its family and model numbers where it lists them
    (``platform.processor()`` where there is none).

    A virtual machine's name can stand for several generations: "AMD EPYC" is Zen 1 at family 23, model 1 and
    Zen 3 at family 25, and a timing on one is not a timing on the other.

    :param path: the cpuinfo file to read.
    """
    import platform

    name = _cpuinfo_field("model name", path) or platform.processor() or platform.machine()
    family, model = _cpuinfo_field("cpu family", path), _cpuinfo_field("model", path)
    return f"{name} (family {family}, model {model})" if family and model else name


def cpu_has_native_bf16() -> tuple[bool, str]:
    """Whether this CPU computes bf16 natively, and the evidence: torch's (private) probes, else the CPU flags."""
    probes = [getattr(th.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
    if all(callable(probe) for probe in probes):
        try:
            avx512_bf16, amx = (bool(probe()) for probe in probes)
            return avx512_bf16 or amx, f"torch reports avx512_bf16={avx512_bf16}, amx={amx}"
        except RuntimeError:
            pass
    found = sorted(set(NATIVE_BF16_CPU_FLAGS) & cpu_flags())
    return bool(found), f"CPU flags: {', '.join(found) if found else 'no ' + ' / '.join(NATIVE_BF16_CPU_FLAGS)}"


def resolve_bf16(setting: bool | str, device: th.device) -> tuple[bool, str]:
    """``(use_bf16, why)`` for a ``bf16`` setting of ``True``, ``False`` or ``"auto"`` on ``device``.

    :param setting: ``True``, ``False`` or ``"auto"``.
    :param device: the device the model trains on.
    """
    if check_bf16_setting(setting) == "auto":
        if device.type == "cuda":
            native = th.cuda.is_bf16_supported()
            return native, f"auto: the GPU {'supports' if native else 'does not support'} bf16"
        if device.type == "cpu":
            native, why = cpu_has_native_bf16()
            return native, f"auto: {why}"
        return False, f"auto: no bf16 probe for device {device.type!r}, fp32"
    return setting, f"forced by bf16={setting}"
