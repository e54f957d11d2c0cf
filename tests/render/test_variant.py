"""The variant choice: cuda_ad_rgb on a GPU, else llvm_ad_rgb with LLVM >= 19, else scalar_rgb
with a warning that says why and how to fix it; an explicit request overrides."""

import re
from pathlib import Path

import pytest

from render import RenderError, RenderWarning
from render import variant as V

ALL = ["scalar_rgb", "llvm_ad_rgb", "cuda_ad_rgb"]


@pytest.fixture
def machine(monkeypatch):
    def make(cuda=False, llvm=(19, 1, 7), compiled=ALL):
        monkeypatch.setattr(V, "_cuda_available", lambda: cuda)
        monkeypatch.setattr(V, "_llvm_version", lambda: llvm)
        monkeypatch.setattr(V, "_compiled_variants", lambda: list(compiled))
    return make


def test_a_gpu_gets_cuda(machine):
    machine(cuda=True)
    assert V.choose_variant().name == "cuda_ad_rgb"


def test_no_gpu_gets_llvm_when_llvm_19_is_there(machine):
    machine(cuda=False, llvm=(19, 1, 7))
    c = V.choose_variant()
    assert c.name == "llvm_ad_rgb" and c.warning is None


@pytest.mark.parametrize("llvm", [None, (15, 0, 7), (16, 0, 6), (14, 0, 6)])
def test_without_llvm_19_falls_back_to_scalar_with_a_warning_that_says_how_to_fix_it(machine, llvm):
    machine(cuda=False, llvm=llvm)
    c = V.choose_variant()
    assert c.name == "scalar_rgb"
    assert "libllvm19" in c.warning and "DRJIT_LIBLLVM_PATH" in c.warning
    assert ("no libLLVM" in c.warning) if llvm is None else (f"LLVM {llvm[0]}" in c.warning)


def test_cuda_compiled_out_falls_through_to_llvm(machine):
    machine(cuda=True, compiled=["scalar_rgb", "llvm_ad_rgb"])
    assert V.choose_variant().name == "llvm_ad_rgb"


def test_set_variant_warns_on_the_fallback(machine, monkeypatch):
    import mitsuba as mi

    machine(cuda=False, llvm=None)
    chosen = []
    monkeypatch.setattr(mi, "set_variant", lambda name: chosen.append(name))
    with pytest.warns(RenderWarning, match="scalar_rgb"):
        V.set_variant(None)
    assert chosen == ["scalar_rgb"]


def test_a_request_overrides_the_automatic_choice(machine):
    machine(cuda=True)
    assert V.choose_variant("scalar_rgb").name == "scalar_rgb"


@pytest.mark.parametrize("requested,kw,match", [
    ("nonsense_rgb", {}, "not available"),
    ("cuda_ad_rgb", {"cuda": False}, "needs a CUDA GPU"),
    ("llvm_ad_rgb", {"llvm": (15, 0, 7)}, "needs libLLVM >= 19, found LLVM 15"),
])
def test_impossible_requests_are_refused_saying_why(machine, requested, kw, match):
    machine(**kw)
    with pytest.raises(RenderError, match=match):
        V.choose_variant(requested)


def _loaded_libllvm_versions():
    """(major, minor) of each libLLVM mapped into this process, read from its file name
    (libLLVM.so.19.1, libLLVM-19.so, libLLVM.so.19): what Dr.Jit really loaded."""
    maps = Path("/proc/self/maps").read_text()
    found = set()
    for name in set(re.findall(r"libLLVM[^/\s]*", maps)):
        m = re.match(r"libLLVM(?:-|\.so\.)(\d+)(?:\.(\d+))?", name)
        if m:
            found.add((int(m.group(1)), int(m.group(2) or 0)))
    return found


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="reads /proc/self/maps (Linux)")
def test_the_real_probe_reports_the_libllvm_this_process_loaded():
    v = V._llvm_version()
    loaded = _loaded_libllvm_versions()
    if v is None:
        assert not any(major >= 19 for major, _ in loaded), loaded
    else:
        assert len(v) == 3 and all(type(x) is int for x in v)
        assert (v[0], v[1]) in loaded or (v[0], 0) in loaded, (v, loaded)
    # The automatic choice follows from what is loaded: CUDA first, then LLVM >= 19.
    c = V.choose_variant()
    if V._cuda_available():
        assert c.name == "cuda_ad_rgb"
    elif any(major >= 19 for major, _ in loaded):
        assert c.name == "llvm_ad_rgb" and c.warning is None
    else:
        assert c.name == "scalar_rgb" and "libllvm19" in c.warning
