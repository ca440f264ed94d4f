"""``nbdi rl``: downstream RL with flat SAC or skill-space SAC on SPiRL / NBDI skills."""

from __future__ import annotations

import argparse

from ..io import json_line


def add_commands(sub: argparse._SubParsersAction) -> None:
    from ..cli_args import add_config_arguments, add_run_arguments
    from ..methods import METHODS

    p = sub.add_parser(
        "rl", help="downstream RL: flat SAC, or SAC over SPiRL / NBDI skills (semi-MDP)",
        description="Train an agent on ENV. --method sac: flat SAC on actions. --method spirl|nbdi (and the "
                    "other methods of the registry, nbdi/methods.py, listed under --method): "
                    "SAC over skills z of a skill model (--skills RUN from `nbdi skills fit` in that mode), "
                    "with a KL penalty to the skill prior tuned toward a target divergence; a skill runs "
                    "until its termination head fires (nbdi) or for H steps, and the agent decides again "
                    "at the very next step. E environments step in lock-step with the decoder batched "
                    "across them. Writes RUN/metrics.csv (env steps, return, success, evaluation, "
                    "skill-length histogram, KL, omega, losses), TensorBoard scalars in RUN/tb, plots, "
                    "and checkpoints with the replay buffer: a killed run continues with --resume.")
    p.add_argument("--env", metavar="ENV", help="Gymnasium id (default nbdi/Maze40-v0; also nbdi/Maze30-v0, "
                   "Pendulum-v1, any registered id with a Box action space)")
    p.add_argument("--method", choices=list(METHODS), metavar="METHOD",
                   help="a method of the registry (default nbdi): " + "; ".join(
                       f"{m.name}: {m.summary}" for m in METHODS.values()))
    p.add_argument("--skills", metavar="RUN", help="skill model run folder (skill methods; the model's mode and "
                   "H must be the method's)")
    p.add_argument("--novelty", metavar="RUN", help="novelty model run folder (`nbdi novelty fit`), for "
                   "sac-novelty and nbdi-notermdistr")
    p.add_argument("--labels", metavar="FILE", help="labels.h5 of `nbdi novelty label` whose threshold the "
                   "run-time novelty uses (sac-novelty, nbdi-notermdistr)")
    p.add_argument("--offline", metavar="RUN", help="offline policy run folder (`nbdi offline fit`), for bc-sac "
                   "and iql-sac")
    p.add_argument("--out", required=True, metavar="RUN")
    p.add_argument("--steps", type=int, help="environment steps in all, summed over the environments (default "
                   "300000); a multiple of --envs, since the environments step in lock-step. Updates start "
                   "after learning_starts env steps (default 5000; --set learning_starts=N)")
    p.add_argument("--seed", type=int)
    p.add_argument("--envs", type=int, help="environments stepped in lock-step (default 8)")
    add_config_arguments(p)
    add_run_arguments(p)
    p.set_defaults(func=cmd_rl)

    from ..methods import OFFLINE_ALGOS as ALGOS

    p = sub.add_parser(
        "offline", help="a flat policy learnt offline from demonstrations (for bc-sac, iql-sac)",
        description="`nbdi offline fit --data PATH --algo bc|iql --out RUN`: behaviour cloning, or Implicit "
                    "Q-Learning (expectile 0.7, inverse temperature 0.5; reward 1 on each demonstration's last "
                    "transition), of flat SAC's actor on the demonstrations (raw states, and stacked views where "
                    "the data has them). `nbdi rl --method bc-sac|iql-sac --offline RUN` starts from it.")
    gsub = p.add_subparsers(dest="offline_command", required=True, metavar="COMMAND")
    f = gsub.add_parser("fit", help="train the offline policy", description="Train the offline policy on PATH; "
                        "RUN/checkpoints/best.pt holds it, RUN/metrics.csv its losses and held-out NLL.")
    f.add_argument("--data", required=True, metavar="PATH")
    f.add_argument("--algo", choices=list(ALGOS), help="bc (default) or iql")
    f.add_argument("--out", required=True, metavar="RUN")
    f.add_argument("--steps", type=int, help="gradient steps (default 20000)")
    f.add_argument("--seed", type=int)
    add_config_arguments(f)
    f.add_argument("--overwrite", action="store_true", help="replace an existing run folder")
    f.set_defaults(func=cmd_offline_fit)


def cmd_rl(args: argparse.Namespace) -> int:
    from ..cli_args import config_from_args
    from .train import RLConfig, train_rl

    cfg = config_from_args(RLConfig, args, {k: k for k in (
        "env", "method", "skills", "novelty", "labels", "offline", "steps", "seed", "envs")})
    summary = train_rl(cfg, args.out, resume=args.resume, overwrite=args.overwrite)
    print(json_line(summary))
    return 0


def cmd_offline_fit(args: argparse.Namespace) -> int:
    from ..cli_args import config_from_args
    from .offline import OfflineFitConfig, fit_offline

    cfg = config_from_args(OfflineFitConfig, args, {k: k for k in ("data", "algo", "steps", "seed")})
    summary = fit_offline(cfg, args.out, overwrite=args.overwrite)
    print(json_line(summary))
    return 0
