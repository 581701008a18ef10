"""The training loops' shared optimizer: the fused AdamW makes torch's per-tensor update."""

from __future__ import annotations

import copy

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
