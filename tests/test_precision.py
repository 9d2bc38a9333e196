"""bf16 only where the processor has it: ``bf16="auto"`` against the CPU's own report."""

import gymnasium as gym
import pytest
import torch as th

import sb3_robokoop  # noqa: F401  (registers the ids)
from sb3_robokoop import RoboKoop, precision
from sb3_robokoop.precision import cpu_flags, cpu_has_native_bf16, resolve_bf16

ICE_LAKE = "processor\t: 0\nflags\t\t: fpu sse2 avx2 avx512f avx512bw avx512_vnni\n"
SAPPHIRE_RAPIDS = "processor\t: 0\nflags\t\t: fpu sse2 avx2 avx512f avx512_bf16 amx_bf16 amx_tile\n"


@pytest.mark.parametrize("cpuinfo,native", [(ICE_LAKE, False), (SAPPHIRE_RAPIDS, True)])
def test_without_torch_probes_the_cpu_flags_decide(tmp_path, monkeypatch, cpuinfo, native):
    path = tmp_path / "cpuinfo"
    path.write_text(cpuinfo)
    for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"):
        monkeypatch.delattr(th.cpu, name, raising=False)
    monkeypatch.setattr(precision, "cpu_flags", lambda: cpu_flags(str(path)))
    found, why = cpu_has_native_bf16()
    assert found is native and "CPU flags" in why
    assert resolve_bf16("auto", th.device("cpu"))[0] is native


def test_torch_probes_agree_with_proc_cpuinfo():
    flags = cpu_flags()
    if not flags:
        pytest.skip("no /proc/cpuinfo flags on this machine")
    assert cpu_has_native_bf16()[0] == bool({"avx512_bf16", "amx_bf16"} & flags)


@pytest.mark.parametrize("setting", [True, False])
def test_forcing_wins_over_the_hardware(monkeypatch, setting):
    monkeypatch.setattr(precision, "cpu_has_native_bf16", lambda: (not setting, "patched"))
    assert resolve_bf16(setting, th.device("cpu")) == (setting, f"forced by bf16={setting}")


@pytest.mark.parametrize("bad", ["yes", 1, None, "true"])
def test_bad_setting_names_the_parameter(bad):
    with pytest.raises(ValueError, match="bf16 must be True, False or 'auto'"):
        RoboKoop("MlpPolicy", gym.make("RoboKoop/LinearPointMass-v0", observation="state"), bf16=bad)


def test_auto_is_resolved_again_on_load(tmp_path, monkeypatch):
    """A model saved with bf16="auto" where bf16 is native trains in fp32 when loaded where it is not."""
    env = gym.make("RoboKoop/LinearPointMass-v0", observation="state")
    monkeypatch.setattr(precision, "cpu_has_native_bf16", lambda: (True, "patched: native"))
    model = RoboKoop("MlpPolicy", env, bf16="auto", buffer_size=10, device="cpu")
    assert model.use_bf16 and "patched: native" in model.bf16_reason
    model.save(tmp_path / "m.zip")
    monkeypatch.setattr(precision, "cpu_has_native_bf16", lambda: (False, "patched: emulated"))
    loaded = RoboKoop.load(tmp_path / "m.zip", device="cpu")
    assert loaded.bf16 == "auto" and not loaded.use_bf16 and "emulated" in loaded.bf16_reason
