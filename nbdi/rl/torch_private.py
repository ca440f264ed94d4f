"""The private PyTorch calls the analytic SAC update makes, each behind one function.

Each is used only where no public call is as fast (docs/rl.md gives the measurements), and
``tests/test_torch_private.py`` checks each against its public equivalent, so that a PyTorch
release that changes one fails there, loudly, rather than in a training run.

* :func:`relu_backward`: ``aten.threshold_backward``, the gradient through a ReLU in one pass
  (``grad * (x > 0)`` is two passes and an allocation);
* :func:`fused_adam_step`: a fused ``torch.optim.Adam``'s kernel ``torch._fused_adam_`` called
  on the optimiser's own state, without ``Optimizer.step``'s per-call bookkeeping.
"""

from __future__ import annotations

import torch


def relu_backward(grad: torch.Tensor, relu_output: torch.Tensor) -> torch.Tensor:
    """``grad`` where ``relu_output > 0``, else 0: the gradient of a ReLU's input."""
    return torch.ops.aten.threshold_backward(grad, relu_output, 0)


def fused_adam_step(opt: torch.optim.Adam) -> None:
    """``opt.step()`` for a fused, plain Adam with one parameter group: the same arithmetic on the
    same state tensors. Falls back to ``opt.step()`` while the state does not exist yet (the
    first step creates it) and for any option this call does not cover."""
    group = opt.param_groups[0]
    params = group["params"]
    states = [opt.state.get(p) for p in params]
    if len(opt.param_groups) != 1 or any(not s for s in states) or not group.get("fused") or group["amsgrad"] \
            or group["maximize"] or group.get("decoupled_weight_decay") or torch.is_tensor(group["lr"]):
        opt.step()
        return
    steps = [s["step"] for s in states]
    for step in steps:
        step.add_(1)
    beta1, beta2 = group["betas"]
    torch._fused_adam_(params, [p.grad for p in params], [s["exp_avg"] for s in states],
                       [s["exp_avg_sq"] for s in states], [], steps, amsgrad=False, lr=group["lr"],
                       beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"], eps=group["eps"],
                       maximize=False, grad_scale=None, found_inf=None)
