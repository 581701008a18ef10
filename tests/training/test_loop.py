"""The training loops' shared pieces: the fused AdamW makes torch's per-tensor update, and
the allocator setting keeps a step's large buffers mapped."""

from __future__ import annotations

import copy
import platform
import subprocess
import sys

import pytest
import torch

from assemlm.training.loop import adamw


def test_the_fused_adamw_makes_the_per_tensor_update():
    """50 clipped steps of an embedding and a head: both optimizers give the same weights up to
    float32 rounding (and the weight decay is applied: without it they differ)."""
    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Embedding(1000, 16), torch.nn.Linear(16, 1000))
    tokens, targets = torch.randint(0, 1000, (64,)), torch.randint(0, 1000, (64,))
    models = [copy.deepcopy(model) for _ in range(3)]
    optimizers = [
        adamw(models[0].parameters(), 5e-3, weight_decay=0.1),
        torch.optim.AdamW(models[1].parameters(), lr=5e-3, weight_decay=0.1, foreach=False),
        torch.optim.AdamW(models[2].parameters(), lr=5e-3, weight_decay=0.0, foreach=False),
    ]
    assert optimizers[0].defaults["fused"]
    for _ in range(50):
        for m, optimizer in zip(models, optimizers):
            loss = torch.nn.functional.cross_entropy(m(tokens), targets)
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(m.parameters(), 1.0)
            optimizer.step()

    def largest_difference(a, b) -> float:
        return max((p - q).abs().max().item() for p, q in zip(a.parameters(), b.parameters()))

    assert largest_difference(models[0], models[1]) < 1e-5
    assert largest_difference(models[0], models[2]) > 1e-3


#: 50 allocations of the tiny profile's embedding gradient (39 MB), each freed before the
#: next, in a fresh process (``keep`` first applies ``keep_freed_memory``): how many of them
#: took minor page faults (more than 1,000: freshly mapped memory).
FAULTING_REALLOCATIONS = """
import resource, sys, torch
from assemlm.training.loop import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory()
def faults() -> int:
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    grad = torch.ones(151_936, 64)
    del grad
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
print(sum(faults() > 1000 for _ in range(50)))
"""


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="keep_freed_memory sets glibc's malloc")
def test_kept_memory_serves_later_steps_without_page_faults():
    """Under malloc's defaults every allocation of a 39 MB buffer is mapped afresh (a fault
    per 4 KiB page); with freed memory kept, the heap grows for the first few (alignment
    leaves some freed blocks a few bytes short) and then serves the rest without faults."""

    def faulting(mode: str) -> int:
        out = subprocess.run([sys.executable, "-c", FAULTING_REALLOCATIONS, mode], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        return int(out.stdout)

    assert faulting("default") >= 45
    assert faulting("keep") <= 10
