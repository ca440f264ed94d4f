"""Downstream RL throughput, side by side in one run.

  python benchmarks/bench_rl.py            # needs stable-baselines3 for (a): pip install -e .[bench]

(a) SAC gradient updates per second, ours against stable-baselines3's SAC with the same networks
    (actor and two critics 256x256 ReLU MLPs), batch 256, both on this process's torch threads,
    replay buffers filled with the same random transitions. Two shapes: Pendulum (obs 3, action
    1) and kitchen-sized (obs 60, action 9). Ours with each ``sac.update`` (nbdi/rl/sac_updates.py:
    reference = autograd, analytic = hand-derived, compiled = the analytic update as one
    torch.compile'd graph, timed after its compile), the default (``auto``) marked, and, where the
    CPU has native bf16, the analytic and compiled updates with ``sac.precision=bf16`` (mixed
    precision on the 256 x 256 products). Denormal floats are flushed to zero in this process
    (``sac.flush_denormals``, our default), for stable-baselines3 too; the fastest variant and
    stable-baselines3 are also timed with denormals kept, for scale.
(b) Skill rollouts on the 40x40 maze: 8 PointMaze environments in lock-step, the skill decoder
    (views + state, closed loop) batched across them, the policy choosing new skills at once
    when one ends (the training loop's collector, executor and policy, without updates), with
    the networks on PyTorch and on ONNX Runtime (``executor: torch | onnxruntime``). Env steps
    per second; target at least 10,000.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import torch

from nbdi.defaults import MAX_SKILL_LENGTH, SKILL_GAMMA
from nbdi.precision import cpu_has_native_bf16, flush_denormals, resolve_precision
from nbdi.rl.replay import ReplayBuffer
from nbdi.rl.sac import SAC, SACConfig
from nbdi.rl.sac_updates import make_update, resolve_update

# issue 53: the default update against stable-baselines3's (3x where the CPU has native bf16), and
# the skill rollouts on the 40x40 maze
SB3_TARGET = 3.0 if cpu_has_native_bf16() else 2.5
ROLLOUT_TARGET = 15_000


def _random_transitions(n: int, obs_dim: int, act_dim: int) -> dict:
    rng = np.random.default_rng(0)
    return {"state": rng.standard_normal((n, obs_dim)), "next_state": rng.standard_normal((n, obs_dim)),
            "action": rng.uniform(-1, 1, (n, act_dim)), "reward": rng.standard_normal(n), "k": np.ones(n),
            "done": np.zeros(n)}


def ours(obs_dim: int, act_dim: int, update: str, precision: str = "fp32"):
    """A function ``run(n)`` doing ``n`` of our updates, warmed up (and compiled, when compiled)."""
    sac = SAC(SACConfig(update=update, precision=precision), obs_dim, act_dim)
    step = make_update(sac)
    buf = ReplayBuffer(100_000, obs_dim, act_dim)
    buf.add(_random_transitions(100_000, obs_dim, act_dim))
    rng = np.random.default_rng(0)

    def run(n: int) -> None:
        for _ in range(n):
            step(buf.sample(256, rng))

    run(20)
    return run


def sb3(obs_dim: int, act_dim: int):
    """The same for stable-baselines3's SAC (its ``train`` samples its own replay buffer)."""
    import gymnasium as gym
    from stable_baselines3 import SAC as SB3SAC

    class Box(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        action_space = gym.spaces.Box(-1, 1, (act_dim,), np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(obs_dim, np.float32), {}

        def step(self, a):
            return np.zeros(obs_dim, np.float32), 0.0, False, False, {}

    model = SB3SAC("MlpPolicy", Box(), batch_size=256, buffer_size=100_000, learning_starts=0,
                   policy_kwargs={"net_arch": [256, 256]}, device="cpu", verbose=0)
    n = 100_000
    data = _random_transitions(n, obs_dim, act_dim)
    rb = model.replay_buffer
    rb.observations[:n, 0] = data["state"]
    rb.next_observations[:n, 0] = data["next_state"]
    rb.actions[:n, 0] = data["action"]
    rb.rewards[:n, 0] = data["reward"]
    rb.pos, rb.full = 0, True
    model._setup_learn(total_timesteps=1, progress_bar=False)
    model.train(gradient_steps=20, batch_size=256)
    return lambda k: model.train(gradient_steps=k, batch_size=256)


PRODUCTS = {"aten::mm": torch.mm, "aten::addmm": torch.addmm, "aten::bmm": torch.bmm, "aten::baddbmm": torch.baddbmm}


def traced_floor_ms(obs_dim: int, act_dim: int, update: str, reps: int = 100) -> tuple[float, int]:
    """The matrix products one of our updates (``update``) actually calls, traced with the profiler
    over one update (their shapes as recorded), then timed alone on random operands: ``(ms per
    update, products per update)``. A floor for that implementation, from its own calls."""
    sac = SAC(SACConfig(update=update), obs_dim, act_dim)
    step = make_update(sac)
    buf = ReplayBuffer(10_000, obs_dim, act_dim)
    buf.add(_random_transitions(10_000, obs_dim, act_dim))
    rng = np.random.default_rng(0)
    for _ in range(3):
        step(buf.sample(256, rng))
    batch = buf.sample(256, rng)
    with torch.profiler.profile(record_shapes=True) as prof:
        step(batch)
    calls = []
    for ev in prof.events():
        fn = PRODUCTS.get(ev.name)
        shapes = [tuple(sh) for sh in ev.input_shapes if sh]
        if fn is not None and len(shapes) >= 2:
            calls.append((fn, [torch.randn(sh) for sh in shapes[:3]]))

    def run_all() -> None:
        for fn, args in calls:
            fn(*args)
    run_all()
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps // 5):
            run_all()
        times.append((time.perf_counter() - t0) / (reps // 5))
    return 1e3 * float(np.median(times)), len(calls)


def updates_per_s(variants: dict, seconds: float, rounds: int = 8) -> dict[str, float]:
    """Interleaved rounds (this VM's speed drifts), the median rate of each variant."""
    rates = {name: [] for name in variants}
    for _ in range(rounds):
        for name, run in variants.items():
            count, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds:
                run(25)
                count += 25
            rates[name].append(count / (time.perf_counter() - t0))
    return {name: float(np.median(r)) for name, r in rates.items()}


def _denormals_kept(run):
    """``run`` with denormal floats computed as such (the CPU's default), then flushed again."""
    def kept(n: int) -> None:
        flush_denormals(False)
        try:
            run(n)
        finally:
            flush_denormals(True)
    return kept


class _Timed:
    """``fn`` with the seconds spent in it added to ``totals[name]``."""

    def __init__(self, fn, totals: dict, name: str):
        self.fn, self.totals, self.name = fn, totals, name
        totals[name] = 0.0

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        out = self.fn(*args, **kwargs)
        self.totals[self.name] += time.perf_counter() - t0
        return out


def rollout_skills(skills_run: str | None):
    """``(model, normaliser, horizon)`` of the skills every rollout rate below is timed on: a
    fitted run's, or an untrained model of the maze shapes (the same cost per step) whose
    termination head is silenced, so that its skills run ``H`` steps as most of a fitted NBDI
    model's do. One model for every executor, so that their rates count the same skills."""
    from nbdi.data.preprocess import Normaliser
    from nbdi.skills.model import SkillModel, SkillModelConfig

    if skills_run:
        from nbdi.skills.train import LoadedSkills

        sk = LoadedSkills.load(skills_run)
        return sk.model, sk.normaliser, sk.horizon
    torch.manual_seed(0)
    model = SkillModel(SkillModelConfig(termination_head="shared"), 4, 2, termination=True,
                       image_shape=(32, 32, 6)).eval()
    with torch.no_grad():
        model.decoder[-1].bias[-1] = -30.0  # p(end) ~ 1e-13: every skill runs H steps
    return model, Normaliser(np.zeros(4, np.float32), np.ones(4, np.float32)), MAX_SKILL_LENGTH


def skill_rollout_steps_per_s(seconds: float, skills, n_envs: int = 8,
                              backend: str = "auto", parts: dict | None = None) -> tuple[float, float, float]:
    """Env steps/s of the training loop's rollouts (the collector, the executor and the policy of
    :class:`~nbdi.rl.train.Learner`, on ``backend``), no updates, with ``skills`` from
    :func:`rollout_skills`; then the environments alone. ``parts``: filled with where a lock-step's
    time goes, in us per lock-step (timers around the decoder, the environments' step and the
    policy's choices; the rest is bookkeeping)."""
    import gymnasium as gym

    import nbdi.envs  # noqa: F401
    from nbdi.rl.collector import EnvBatch, SMDPCollector
    from nbdi.rl.executor import RolloutPolicy, make_skill_executor

    model, norm, horizon = skills
    torch.manual_seed(1)  # the policy's weights and draws: the same for every executor
    np.random.seed(1)
    sac = SAC(SACConfig(), 4, model.cfg.latent_dim, model.image_shape, skill_model=model)
    policy = RolloutPolicy(sac, model.image_shape, backend)
    envs = EnvBatch(lambda i: gym.make("nbdi/Maze40-v0"), n_envs, seed=0)
    totals: dict = {}
    timed = parts is not None
    executor = make_skill_executor(model, backend)
    col = SMDPCollector(envs, _Timed(executor, totals, "decoder") if timed else executor, horizon=horizon,
                        gamma=SKILL_GAMMA, choice_dim=model.cfg.latent_dim, preprocess=norm)
    choose = policy.choose
    if timed:
        envs.step = _Timed(envs.step, totals, "environments")
        choose = _Timed(choose, totals, "choices")
    col.reset()

    def lockstep():
        idx = np.flatnonzero(col.need_choice)
        if len(idx):
            col.set_choices(idx, choose(col.state[idx], col.view[idx]))
        return col.step()

    for _ in range(50):
        lockstep()
    for name in totals:
        totals[name] = 0.0
    n, t0 = 0, time.perf_counter()
    col.skill_lengths.clear()
    while time.perf_counter() - t0 < seconds:
        lockstep()
        n += n_envs
    elapsed = time.perf_counter() - t0
    sps = n / elapsed
    if timed:
        locksteps = n // n_envs
        parts.update({name: 1e6 * v / locksteps for name, v in totals.items()})
        parts["bookkeeping"] = 1e6 * (elapsed - sum(totals.values())) / locksteps
        del envs.step  # the environments alone (below) untimed
    # for scale: the environments alone, random actions
    t0, m = time.perf_counter(), 0
    while time.perf_counter() - t0 < seconds / 2:
        envs.step(np.random.uniform(-1, 1, (n_envs, 2)))
        m += n_envs
    return sps, m / (time.perf_counter() - t0), float(np.mean(col.skill_lengths))


def main() -> None:
    seconds = 5.0
    skills_run = sys.argv[1] if len(sys.argv) > 1 else None
    flush_denormals()  # what our SAC sets (sac.flush_denormals); for every variant below
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, denormals flushed to zero "
          "(unless said otherwise)")
    print("(a) SAC updates/s, batch 256, actor + 2 critics of 256x256 (median of 8 interleaved rounds)")
    sb3_ratios: dict[str, float] = {}
    for name, (o, a) in {"Pendulum (obs 3, act 1)": (3, 1), "kitchen-sized (obs 60, act 9)": (60, 9)}.items():
        default = resolve_update(SAC(SACConfig(), o, a)) + ", " + resolve_precision(SACConfig().precision)
        variants = {}
        precisions = ("fp32", "bf16") if cpu_has_native_bf16() else ("fp32",)
        for update in ("reference", "analytic", "compiled"):
            for precision in precisions if update != "reference" else ("fp32",):
                label = f"{update}, {precision}"
                variants[label + (" (default)" if label == default else "")] = ours(o, a, update, precision)
        fastest = list(variants)[-1]
        variants[f"{fastest}, denormals kept"] = _denormals_kept(variants[fastest])
        try:
            variants["stable-baselines3"] = sb3(o, a)
            variants["stable-baselines3, denormals kept"] = _denormals_kept(variants["stable-baselines3"])
        except ImportError:
            print("  stable-baselines3 is not installed (pip install -e .[bench]): no ratios")
        rates = updates_per_s(variants, seconds / 5)
        base = rates.get("stable-baselines3")
        default_label = next(v for v in rates if v.endswith("(default)"))
        if base:
            sb3_ratios[name.split(" ")[0].lower()] = rates[default_label] / base
        print(f"  {name}:")
        for v, r in rates.items():
            ratio = f"  {r / base:.2f}x stable-baselines3" if base and v != "stable-baselines3" else ""
            print(f"    {v:44s} {r:7.0f} updates/s{ratio}")
        traced, n_products = traced_floor_ms(o, a, "analytic")
        bound = f" = {1e3 / traced / base:.2f}x stable-baselines3" if base else ""
        print(f"    {'the analytic update, its own products traced':44s} {traced:7.2f} ms per update ({n_products} "
              f"products; the compiled graph calls the same): at most {1e3 / traced:.0f} updates/s{bound}")
    where = f" ({skills_run})" if skills_run else " (an untrained model, skills of H steps)"
    skills = rollout_skills(skills_run)
    rollout = {}
    for backend in ("torch", "onnxruntime"):
        sps, env_only, mean_k = skill_rollout_steps_per_s(seconds, skills, backend=backend)
        rollout[backend] = sps
        print(f"(b) skill rollouts, Maze40, 8 envs, batched decoder{where}, {backend}: {sps:7.0f} env steps/s "
              f"; environments alone {env_only:7.0f} steps/s; mean skill length {mean_k:.1f}")
    parts: dict = {}
    sps, _, _ = skill_rollout_steps_per_s(seconds, skills, parts=parts)
    print(f"    where a lock-step of 8 goes (onnxruntime, timed run: {sps:.0f} env steps/s): "
          + ", ".join(f"{name} {us:.0f} us" for name, us in parts.items()))
    # for scale: the per-call costs of the decoder and the policy are spread over more environments
    sps32, env32, _ = skill_rollout_steps_per_s(seconds, skills, n_envs=32)
    print(f"    the same with 32 envs (onnxruntime): {sps32:7.0f} env steps/s; environments alone {env32:7.0f} steps/s")
    for name, ratio in sb3_ratios.items():
        print(f"target sac-vs-sb3-{name} measured {ratio:.2f} required {SB3_TARGET:.1f} "
              f"{'ok' if ratio >= SB3_TARGET else 'short'} (the default update)")
    best = max(rollout.values())
    print(f"target rollout-maze40 measured {best:.0f} required {ROLLOUT_TARGET} "
          f"{'ok' if best >= ROLLOUT_TARGET else 'short'} (env steps/s, the faster executor, 8 envs)")


if __name__ == "__main__":
    main()
