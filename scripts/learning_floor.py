"""How much of PPO's learning phase is SB3 and how much is the network's arithmetic, on ring4
with ``coop-marl train``'s settings (residual PPO; one rollout of the hyper-parameter file's
copies and ``n_steps``), measured in one run.

    python scripts/learning_floor.py [--rounds 5] [--algorithm residual_ppo]

Times, in alternation and as medians over ``--rounds``:

* SB3's ``PPO.train()`` on the rollout: the file's epochs and batch, as ``coop-marl train``
  learns (foreach Adam, no distribution checks, the learning threads of
  ``default_learn_threads``, or ``--threads``);
* the same arithmetic bare: the same policy's two MLPs and heads forward on each minibatch, a
  loss of the same terms (clipped ratio, value error, entropy), backward, gradient clipping and
  the optimizer's step, over the same number of minibatches, without SB3's buffer, logging and
  bookkeeping;
* the bare forward and backward alone (no optimizer step);
* with ``--compiled``, SB3's ``PPO.train()`` again with the policy's ``evaluate_actions`` and the
  optimizer's ``step`` through ``torch.compile`` (inductor; torch's own tanh inside the compiled
  graph, since numpy's kernel cannot be traced), the compilation left out of the timing.

It prints each as µs per agent-step of the rollout, SB3's over the bare loop, and the matrix
products' rate (2 FLOP per multiply-add, forward and the two products of each backward).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--algorithm", default="residual_ppo", choices=["residual_ppo", "ppo"])
    parser.add_argument("--threads", type=int, default=None, help="torch threads learning (default: coop-marl train's)")
    parser.add_argument("--compiled", action="store_true", help="also time train() with torch.compile'd forward and Adam")
    args = parser.parse_args()

    import torch

    from coop_marl.learning import algorithms
    from coop_marl.learning.train import default_learn_threads, hyperparameters, unchecked_distributions
    from coop_marl.learning.vector import vector_env

    algorithm = algorithms.get(args.algorithm)
    _, hp = hyperparameters(args.algorithm, "ring4")
    kw = {"scale": hp["scale"]} if algorithm.mode == "residual" else {}
    vec = vector_env("ring4", hp["num_envs"], algorithm.mode, seed=0, workers=0, **kw)
    model = algorithm.build(vec, hp, 0, "cpu")
    torch.set_num_threads(1)
    with unchecked_distributions():
        model.learn(total_timesteps=1)  # one rollout (and its first train())
    vec.close()
    torch.set_num_threads(args.threads or default_learn_threads())
    samples = model.rollout_buffer.buffer_size * model.rollout_buffer.n_envs
    batches = hp["n_epochs"] * (samples // hp["batch_size"])
    policy = model.policy
    buf = model.rollout_buffer  # the rollout's own numbers: the bare loop's loss is PPO's on them
    obs = torch.as_tensor(buf.observations.reshape(samples, -1))
    act = torch.as_tensor(buf.actions.reshape(samples, -1))
    old_logp = torch.as_tensor(buf.log_probs.reshape(samples))
    adv, ret = torch.as_tensor(buf.advantages.reshape(samples)), torch.as_tensor(buf.returns.reshape(samples))
    gen = torch.Generator().manual_seed(0)

    def bare(step: bool):
        for _ in range(batches):
            idx = torch.randint(0, samples, (hp["batch_size"],), generator=gen)
            values, logp, entropy = policy.evaluate_actions(obs[idx], act[idx])
            ratio = torch.exp(logp - old_logp[idx])
            a = (adv[idx] - adv[idx].mean()) / (adv[idx].std() + 1e-8)
            loss = (-torch.min(a * ratio, a * torch.clamp(ratio, 0.8, 1.2)).mean()
                    + 0.5 * ((ret[idx] - values.flatten()) ** 2).mean() - 0.0 * entropy.mean())
            policy.optimizer.zero_grad()
            loss.backward()
            if step:
                torch.nn.utils.clip_grad_norm_(policy.parameters(), 0.5)
                policy.optimizer.step()

    state = {k: v.clone() for k, v in policy.state_dict().items()}
    optimizer_state = copy.deepcopy(policy.optimizer.state_dict())
    loops = {"SB3 PPO.train()": model.train, "bare loop, with the optimizer": lambda: bare(True),
             "bare forward and backward": lambda: bare(False)}
    if args.compiled:
        loops["SB3 PPO.train(), torch.compile'd forward and Adam"] = compiled_train(model)
    spent: dict[str, list[float]] = {name: [] for name in loops}
    with unchecked_distributions():
        for _ in range(args.rounds):
            for name, run in loops.items():
                policy.load_state_dict(state)  # every round from the same parameters and optimizer state
                policy.optimizer.load_state_dict(optimizer_state)
                t0 = time.perf_counter()
                run()
                spent[name].append(time.perf_counter() - t0)
    med = {name: statistics.median(v) for name, v in spent.items()}

    widths = [int(np.prod(obs.shape[1:]))] + list(hp["net_arch"])
    macs = 2 * sum(a * b for a, b in zip(widths, widths[1:]))  # the actor's and the critic's MLPs
    macs += widths[-1] * (act.shape[1] + 1)  # the heads
    flop = 2 * 3 * macs * hp["batch_size"] * batches  # forward, and backward's two products
    print(f"ring4, {args.algorithm}: one rollout of {samples} agent-steps; {hp['n_epochs']} epochs of batch "
          f"{hp['batch_size']} ({batches} minibatches); {torch.get_num_threads()} torch threads learning")
    print("| loop | µs per agent-step | / bare loop |\n|---|---:|---:|")
    ref = med["bare loop, with the optimizer"]
    for name, t in med.items():
        print(f"| {name} | {t / samples * 1e6:.1f} | {t / ref:.2f} |")
    print(f"matrix products: {flop / 1e9:.2f} GFLOP per rollout, {flop / med['bare forward and backward'] / 1e9:.1f} GFLOP/s "
          "in the bare forward and backward")


def compiled_train(model):
    """``model.train`` with its policy's ``evaluate_actions`` and its optimizer's ``step`` through
    ``torch.compile`` while it runs (the eager ones restored after), compiled once here."""
    import torch

    from coop_marl.learning import activations

    policy = model.policy
    eager = policy.evaluate_actions, policy.optimizer.step
    compiled = torch.compile(eager[0]), torch.compile(eager[1])
    numpy_forward = activations.Tanh.forward

    def forward(self, x):  # numpy's kernel cannot be traced: the compiled graph takes torch's tanh
        return torch.tanh(x) if torch.compiler.is_compiling() else numpy_forward(self, x)

    def run():
        policy.evaluate_actions, policy.optimizer.step = compiled
        activations.Tanh.forward = forward
        try:
            model.train()
        finally:
            policy.evaluate_actions, policy.optimizer.step = eager
            activations.Tanh.forward = numpy_forward

    state = copy.deepcopy(policy.state_dict()), copy.deepcopy(policy.optimizer.state_dict())
    from coop_marl.learning.train import unchecked_distributions

    with unchecked_distributions():  # as the rounds run it
        run()  # the compilation (the caller's rounds start from their own state)
    policy.load_state_dict(state[0])
    policy.optimizer.load_state_dict(state[1])
    return run


if __name__ == "__main__":
    main()
