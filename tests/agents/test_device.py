"""configure_cpu: every hddpg process flushes subnormal floats to zero (bench/denormals.py
shows a DDPG learner on camera frames ~10x slower without it)."""

import torch

from agents.common.device import configure_cpu, cpu_settings, flushes_subnormals


def _survives(x: float) -> bool:
    return (torch.tensor([x], dtype=torch.float32) * 1.5).item() != 0.0


def test_configure_cpu_flushes_subnormals_and_sets_threads():
    threads = torch.get_num_threads()
    try:
        torch.set_flush_denormal(False)
        assert _survives(1e-39)  # subnormal, kept by torch's default
        configure_cpu(1)
        assert not _survives(1e-39)  # flushed
        assert _survives(1e-37)  # normal floats untouched
        assert torch.get_num_threads() == 1
        configure_cpu(None)  # None: threads left as they are
        assert torch.get_num_threads() == 1
    finally:
        torch.set_flush_denormal(False)
        torch.set_num_threads(threads)


def test_the_flush_is_measured_not_remembered():
    try:
        configure_cpu(None)
        assert flushes_subnormals() and "subnormals flushed to zero" in cpu_settings()
        torch.set_flush_denormal(False)
        assert not flushes_subnormals() and "NOT flushed" in cpu_settings()
    finally:
        torch.set_flush_denormal(False)
