"""TD3 learning speed against Stable-Baselines3, measured in one run (a benchmark, never a
test).

Both learners get the same task (``navstack/AerialNav-v0``, the fast aerial env: 26-D
observations, 3-D actions), the same network sizes (actor and twin critics, ReLU hidden
layers), the same mini-batch size, η = 2, one learning step per environment step and the
same torch thread count (``torch.set_num_threads``, set before every timed block). Each
replay buffer is first filled with random-action transitions, then the contestants are
timed in alternating rounds, so that whatever else the machine does falls on both; the
printed rate is each one's median over the rounds, the ratio the median of the rounds'
ratios. Rates are given per wall-clock second and per process CPU second: on a shared
machine the second is the steadier with one thread (time spent descheduled does not
count), while with several it also counts the threads' spinning. Variants:

- ``updates``: learning steps alone (``TD3.update(n)`` against SB3's ``TD3.train(n)``);
- ``with env``: ``learn`` continued for n environment steps, each acting, stepping the
  env, storing and learning (SB3 through its ``DummyVecEnv``);
- ``K agents``: :class:`policy.td3.TD3Batch`, K independent agents (η = 2, 4, 8, ...
  cycling, one seed each) in one batched update; the rate is K × batched steps/s, the
  aggregate learning steps/s of the K agents (and, ``with env``, their env steps/s).

Ours runs in both matmul precisions (``TD3Config.hidden_matmul``): ``ours`` in fp32 as
SB3 does, ``ours bf16`` with the hidden-to-hidden layers' products in bf16.

    python bench/td3_speed.py [--seconds S] [--threads 1 2] [--hidden 256 256]
                              [--batch 256] [--agents 3] [--rounds 10] [--no-env]
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import page
import stable_baselines3
import torch
from stable_baselines3 import TD3 as SB3TD3

import policy  # noqa: F401 (registers the envs)
from policy.precision import HIDDEN_MATMULS
from policy.td3 import TD3, TD3Batch, TD3Config

ENV_ID = "navstack/AerialNav-v0"
DELAYS = (2, 4, 8)


def our_config(
    args: argparse.Namespace, seed: int = 0, policy_delay: int = 2, hidden_matmul: str = "float32"
) -> TD3Config:
    return TD3Config(
        hidden_sizes=tuple(args.hidden),
        batch_size=args.batch,
        buffer_size=100_000,
        start_steps=args.warmup,
        learning_starts=args.warmup,
        policy_delay=policy_delay,
        seed=seed,
        hidden_matmul=hidden_matmul,
    )


def timed(step: Callable[[], object], units: int, seconds: float) -> tuple[float, float]:
    """Units per wall-clock second and per process CPU second of calling ``step``
    (``units`` each) for about ``seconds``."""
    step()  # warm: workspaces, caches
    done, start, cpu_start = 0, time.perf_counter(), time.process_time()
    while True:
        step()
        done += units
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return done / elapsed, done / (time.process_time() - cpu_start)


def race(
    contestants: dict[str, tuple[Callable[[], object], int]],
    threads: int,
    seconds: float,
    rounds: int,
) -> dict[str, list[tuple[float, float]]]:
    """Per contestant, its rates in each round; contestants alternate within a round."""
    rates: dict[str, list[tuple[float, float]]] = {name: [] for name in contestants}
    for _ in range(rounds):
        for name, (step, units) in contestants.items():
            torch.set_num_threads(threads)
            rates[name].append(timed(step, units, seconds / rounds))
    return rates


def report(title: str, rates: dict[str, list[tuple[float, float]]], unit: str) -> None:
    print(f"  {title} [{unit}: per wall-clock second | per process CPU second]")
    for name, values in rates.items():
        line = f"    {name:<13}"
        for clock in (0, 1):
            mine = [v[clock] for v in values]
            line += f" {statistics.median(mine):6.0f}"
            if name != "SB3":
                theirs = [v[clock] for v in rates["SB3"]]
                ratios = [a / b for a, b in zip(mine, theirs, strict=True)]
                line += f" = {statistics.median(ratios):4.2f}x SB3"
                line += f" ({min(ratios):.2f}..{max(ratios):.2f})"
            else:
                line += " " * 22
            line += " |" if clock == 0 else ""
        print(line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="per contestant and variant")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--agents", type=int, default=3, help="K of the batched agents")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--chunk", type=int, default=20, help="learning steps per call")
    parser.add_argument("--warmup", type=int, default=2000, help="random steps stored first")
    parser.add_argument("--no-env", action="store_true", help="skip the variants with env steps")
    page.add_arguments(parser)
    args = parser.parse_args()
    with page.section("td3_speed", "TD3 learning speed against Stable-Baselines3", args):
        race_all(args)


def race_all(args: argparse.Namespace) -> None:

    # Our learner in each matmul precision, alone and as K agents in one batched update.
    solo: dict[str, tuple[TD3, gym.Env[Any, Any]]] = {}
    batched: dict[str, tuple[TD3Batch, list[gym.Env[Any, Any]]]] = {}
    for precision in HIDDEN_MATMULS:
        env = gym.make(ENV_ID)
        agent = TD3(env.observation_space, env.action_space, our_config(args, 0, 2, precision))
        agent.learn(env, args.warmup, seed=0)
        solo[precision] = agent, env
        envs = [gym.make(ENV_ID) for _ in range(args.agents)]
        configs = [
            our_config(args, k, DELAYS[k % len(DELAYS)], precision) for k in range(args.agents)
        ]
        batch = TD3Batch.create(env.observation_space, env.action_space, configs)
        batch.learn(envs, args.warmup, seeds=list(range(args.agents)))
        batched[precision] = batch, envs
    sb3_env = gym.make(ENV_ID)
    sb3 = SB3TD3(
        "MlpPolicy",
        sb3_env,
        policy_kwargs={"net_arch": list(args.hidden)},
        buffer_size=100_000,
        batch_size=args.batch,
        learning_starts=args.warmup,
        train_freq=1,
        gradient_steps=1,
        policy_delay=2,
        device="cpu",
        seed=0,
        verbose=0,
    )
    sb3.learn(args.warmup)

    n = args.chunk
    k = args.agents
    hidden = "-".join(map(str, args.hidden))
    print(
        f"TD3 learning speed, {ENV_ID}: {hidden} ReLU networks, batch {args.batch}, η 2, "
        f"1 env step per learning step"
    )
    print(
        f"{page.cpu_name()}, {os.cpu_count()} logical CPUs; torch {torch.__version__}, "
        f"stable-baselines3 {stable_baselines3.__version__}; {args.rounds} alternating rounds, "
        f"{args.seconds:.0f} s per contestant and variant; medians (and the rounds' range "
        "of the ratio)"
    )
    delays = ", ".join(str(DELAYS[j % len(DELAYS)]) for j in range(k))
    m = 5 * n
    updates: dict[str, tuple[Callable[[], object], int]] = {}
    with_env: dict[str, tuple[Callable[[], object], int]] = {}
    for precision, name in (("float32", "ours"), ("bfloat16", "ours bf16")):
        agent, env = solo[precision]
        batch, envs = batched[precision]
        updates[name] = (functools.partial(agent.update, n), n)
        updates[f"{name} K={k}"] = (functools.partial(batch.update, n), k * n)
        with_env[name] = (functools.partial(agent.learn, env, m), m)
        with_env[f"{name} K={k}"] = (functools.partial(batch.learn, envs, m), k * m)
    updates["SB3"] = (lambda: sb3.train(gradient_steps=n, batch_size=args.batch), n)
    with_env["SB3"] = (lambda: sb3.learn(m, reset_num_timesteps=False), m)
    variants = [("updates (learning steps alone)", updates, "learning steps/s")]
    if not args.no_env:
        variants.append(
            ("with env (act, env step, store, learn)", with_env, "env+learning steps/s")
        )
    for threads in args.threads:
        print(f"threads: {threads} (torch.set_num_threads, both learners)")
        for title, contestants, unit in variants:
            report(title, race(contestants, threads, args.seconds, args.rounds), unit)
    print(f"  (K={k}: η {delays}; aggregate over the K agents)")


if __name__ == "__main__":
    main()
