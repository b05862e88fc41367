"""Train a shared-parameter IPPO actor on the functional env, in pure JAX.

    python policies/train_ippo.py                       # goto_v1, wrench mode
    python policies/train_ippo.py --scenario rendezvous_v1 --iterations 200 --out my.npz

Writes the actor to ``policies/trained/<scenario>_<mode>.npz`` (loadable as
the ``trained`` / ``trained_motion`` policy, ``path = "<that file>"``) and
the learning curve, with the greedy and random policies' evaluation, beside it
as ``<name>_history.npz``. See ``docs/env.md`` ("Training").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from formation.env import FormationEnv, ippo, make_config

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    import jax
    import numpy as np

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="goto_v1")
    p.add_argument("--action-mode", default="wrench", choices=("wrench", "duty", "motion"))
    p.add_argument("--iterations", type=int, default=ippo.PPOConfig.iterations)
    p.add_argument("--n-envs", type=int, default=ippo.PPOConfig.n_envs)
    p.add_argument("--n-steps", type=int, default=ippo.PPOConfig.n_steps)
    p.add_argument("--lr", type=float, default=ippo.PPOConfig.lr)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-episodes", type=int, default=64)
    p.add_argument("--out", default=None, help="output .npz (default policies/trained/<scenario>_<mode>.npz)")
    args = p.parse_args(argv)

    env = FormationEnv(args.scenario, make_config(action_mode=args.action_mode))
    cfg = ippo.PPOConfig(iterations=args.iterations, n_envs=args.n_envs, n_steps=args.n_steps, lr=args.lr, seed=args.seed)

    def log(i, m):
        if i % 10 == 0 or i == cfg.iterations - 1:
            print(f"iter {i:4d}  steps {m['env_steps']:8.0f}  return {m['episode_return']:9.2f}  "
                  f"reward/step {m['reward_per_step']:7.3f}  entropy {m['entropy']:6.3f}  {m['wall_s']:6.1f} s", flush=True)

    params, hist = ippo.train(env, cfg, log=log)
    evaluate = ippo.make_evaluator(env, n_episodes=args.eval_episodes)
    key = jax.random.PRNGKey(10_000 + args.seed)
    trained = np.asarray(evaluate(params["actor"], False, key))
    random = np.asarray(evaluate(params["actor"], True, key))
    print(f"evaluation over {args.eval_episodes} episodes: trained {trained.mean():.2f} +- {trained.std():.2f}, "
          f"random {random.mean():.2f} +- {random.std():.2f}")

    out = Path(args.out) if args.out else ROOT / "policies" / "trained" / f"{args.scenario}_{args.action_mode}.npz"
    out.parent.mkdir(parents=True, exist_ok=True)
    ippo.save(out, params, env, cfg, extra={"eval_trained_return": float(trained.mean()), "eval_random_return": float(random.mean())})
    np.savez(out.with_name(out.stem + "_history.npz"), eval_trained=trained, eval_random=random, **hist)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
