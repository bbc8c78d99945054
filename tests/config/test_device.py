"""Device choice (sdfrecon/config/device.py): the ``device=auto|cpu|cuda[:N]`` setting."""
from __future__ import annotations

import pytest
import torch

from sdfrecon.config.device import resolve_device, synchronize
from sdfrecon.config.errors import ConfigError

has_cuda = torch.cuda.is_available()


@pytest.mark.parametrize("name", ["auto", "AUTO", " auto ", None, ""])
def test_auto_picks_cuda_when_available_else_cpu(name):
    """auto (also empty / None, case-insensitive) is CUDA if present, else the CPU."""
    assert resolve_device(name).type == ("cuda" if has_cuda else "cpu")


@pytest.mark.parametrize("name", ["cpu", "CPU"])
def test_cpu(name):
    """cpu is always available."""
    assert resolve_device(name) == torch.device("cpu")


@pytest.mark.skipif(has_cuda, reason="checks the error on machines without CUDA")
@pytest.mark.parametrize("name", ["cuda", "cuda:1"])
def test_cuda_without_cuda_is_a_config_error(name):
    """Asking for CUDA where there is none is a clear ConfigError naming `device`."""
    with pytest.raises(ConfigError, match="CUDA is not available") as exc:
        resolve_device(name)
    assert exc.value.field == "device"


@pytest.mark.skipif(not has_cuda, reason="needs a CUDA device")
def test_cuda_when_available():
    """cuda and cuda:0 resolve to CUDA devices."""
    assert resolve_device("cuda").type == "cuda"
    assert resolve_device("cuda:0") == torch.device("cuda:0")


@pytest.mark.parametrize("name", ["tpu", "gpu", "mps0"])
def test_unknown_device_names(name):
    """Anything else is refused, and the message lists the accepted values."""
    with pytest.raises(ConfigError, match="expected auto, cpu or cuda") as exc:
        resolve_device(name)
    assert exc.value.field == "device"


def test_synchronize_waits_only_for_cuda(monkeypatch):
    """synchronize() waits for the device's queued work: torch.cuda.synchronize on a CUDA device,
    nothing on the CPU (where work is done when the call returns)."""
    calls = []
    monkeypatch.setattr(torch.cuda, "synchronize", lambda device=None: calls.append(device))
    synchronize(torch.device("cpu"))
    assert calls == []
    synchronize(torch.device("cuda"))
    assert len(calls) == 1
