"""Train Stable-Baselines3 PPO on a scenario with parameter sharing (every
agent is one sub-environment of one shared policy), through the batched
vector env ``formation.env.sb3_vec.FormationVecEnv`` (default: one jitted call
per step for every environment) or SuperSuit over the PettingZoo env
(``--vec supersuit``: one adapter step per env copy). Episode returns and
lengths are logged through ``VecMonitor``.

    python policies/train_sb3.py --timesteps 200000            # goto_v1, wrench mode
    python policies/train_sb3.py --scenario rendezvous_v1 --envs 64

Needs ``stable-baselines3``, ``supersuit`` and ``torch`` (CPU is plenty;
importing this script imports stable-baselines3, through the vector env).
Writes the actor in the same ``.npz`` format as ``policies/train_ippo.py``
(SB3's ``MlpPolicy`` is tanh 64-64 like ours), so it loads as the
``trained`` policy; ``--save-zip`` also keeps SB3's own ``.zip``.
See ``docs/env.md`` ("Training").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from formation.env import FormationEnv, ippo, make_config, parallel_env
from formation.env.sb3_vec import FormationVecEnv

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def make_vec_env(scenario: str, action_mode: str, n_envs: int):
    """SuperSuit's SB3 vector env over ``n_envs`` copies of the PettingZoo env
    (agents that leave are replaced by zero observations: ``black_death``)."""
    import supersuit as ss

    env = parallel_env(scenario=scenario, action_mode=action_mode)
    env = ss.black_death_v3(env)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(vec, n_envs, num_cpus=0, base_class="stable_baselines3"), env


def make_batched_vec_env(scenario: str, action_mode: str, n_envs: int, seed: int = 0):
    """The batched vector env: ``n_envs`` environments x agents, one jitted call per step."""
    return FormationVecEnv(scenario, n_envs, seed=seed, action_mode=action_mode)


def export_actor(model) -> list[dict]:
    """SB3 ``MlpPolicy`` actor (policy net + action net) as our MLP layers."""
    import numpy as np
    import torch

    layers = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    layers.append(model.policy.action_net)
    return [{"w": np.asarray(l.weight.detach().cpu().numpy().T, np.float32), "b": np.asarray(l.bias.detach().cpu().numpy(), np.float32)} for l in layers]


#: Per-agent step entries of the PettingZoo infos summed over each episode and
#: logged (SB3's logger, ``rollout/<name>``) as the mean over finished episodes.
LOGGED = {"air_used_g": ("air_used_kg", 1000.0), "contacts": ("contacts", 1.0), "edge_hits": ("edge_hits", 1.0)}


def cost_logger():
    """An SB3 callback that logs, per finished sub-environment episode (one agent
    of one copy), its air used (g), contact events and edge hits: from the
    episode's ``info["episode_costs"]`` where the vector env reports them per
    episode (``FormationVecEnv``), else summed from the per-step infos
    (SuperSuit over the PettingZoo adapter)."""
    import numpy as np
    from stable_baselines3.common.callbacks import BaseCallback

    class CostLogger(BaseCallback):
        def _on_training_start(self) -> None:
            self.per_episode = bool(getattr(self.training_env.unwrapped, "reports_episode_costs", False))
            self.sums = {k: np.zeros(self.training_env.num_envs) for k in LOGGED}

        def _on_step(self) -> bool:
            infos, dones = self.locals["infos"], self.locals["dones"]
            if self.per_episode:  # nothing to do between episode ends
                for j in np.flatnonzero(dones):
                    costs = infos[j].get("episode_costs", {})
                    for name in LOGGED:
                        if name in costs:
                            self.logger.record_mean(f"rollout/{name}", float(costs[name]))
                return True
            for j, info in enumerate(infos):
                for name, (key, scale) in LOGGED.items():
                    self.sums[name][j] += scale * float(info.get(key, 0.0))
            for j in np.flatnonzero(dones):
                for name in LOGGED:
                    self.logger.record_mean(f"rollout/{name}", float(self.sums[name][j]))
                    self.sums[name][j] = 0.0
            return True

    return CostLogger()


def folderless_logger(verbose: int):
    """SB3's logger for ``learn`` without the folder it would make: SB3 makes an
    empty ``SB3-<date>`` folder in the temporary directory at every ``learn``
    that has no tensorboard log, even at ``verbose=0``, and never removes it.
    Its outputs are the ones SB3 picks by itself (stdout at ``verbose >= 1``)."""
    from stable_baselines3.common.logger import HumanOutputFormat, Logger

    return Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if verbose >= 1 else [])


def main(argv=None) -> int:
    from stable_baselines3 import PPO

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="goto_v1")
    p.add_argument("--action-mode", default="wrench", choices=("wrench", "duty", "motion"))
    p.add_argument("--timesteps", type=int, default=200_000)
    p.add_argument("--envs", type=int, default=16, help="environments (x agents = SB3 sub-environments)")
    p.add_argument("--vec", default="formation", choices=("formation", "supersuit"), help="vector env: the batched one or SuperSuit's")
    p.add_argument("--verbose", type=int, default=1, help="SB3 verbosity (1: a table of ep_rew_mean, ep_len_mean, ... per rollout)")
    p.add_argument("--n-steps", type=int, default=256, help="PPO rollout length per sub-environment")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="output .npz (default policies/trained/<scenario>_<mode>_sb3.npz)")
    p.add_argument("--save-zip", action="store_true", help="also save SB3's own model .zip beside the .npz")
    p.add_argument(
        "--torch-threads", type=int, default=1, help="torch.set_num_threads (0: torch's default); 1 by default, docs/env.md 'SB3 benchmark'"
    )
    args = p.parse_args(argv)
    if args.torch_threads < 0:
        p.error(f"--torch-threads must be >= 0, got {args.torch_threads}")
    if args.torch_threads:
        import torch

        # torch's default intra-op threads wait on each other at every small op of
        # a 64-64 MLP on a small or loaded CPU: one thread ran SB3 PPO 12x faster
        # on the 2-core machine (docs/env.md, "SB3 benchmark").
        torch.set_num_threads(args.torch_threads)

    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor

    set_random_seed(args.seed)
    if args.vec == "formation":
        vec = make_batched_vec_env(args.scenario, args.action_mode, args.envs, args.seed)
    else:
        vec, _ = make_vec_env(args.scenario, args.action_mode, args.envs)
        # SB3 seeds a vec env through `venv.seed()`, which SuperSuit's ConcatVecEnv
        # lacks: seed the PettingZoo envs at their first reset.
        vec.venv.reset(seed=args.seed)  # ConcatVecEnv seeds its copies seed, seed + 1, ...
    vec = VecMonitor(vec)  # episode returns and lengths into SB3's log (ep_rew_mean, ep_len_mean)
    model = PPO(
        "MlpPolicy",
        vec,
        n_steps=args.n_steps,
        batch_size=min(64, args.n_steps * vec.num_envs),
        learning_rate=1e-3,
        gamma=0.98,
        verbose=args.verbose,
        device="cpu",
    )
    model.set_logger(folderless_logger(args.verbose))
    model.learn(total_timesteps=args.timesteps, callback=cost_logger())
    vec.close()
    returns = [e["r"] for e in model.ep_info_buffer]
    if returns:
        print(f"last {len(returns)} episodes (per agent): mean return {sum(returns) / len(returns):.2f}")

    out = Path(args.out) if args.out else ROOT / "policies" / "trained" / f"{args.scenario}_{args.action_mode}_sb3.npz"
    out.parent.mkdir(parents=True, exist_ok=True)
    fenv = FormationEnv(args.scenario, make_config(action_mode=args.action_mode))
    ippo.save(out, {"actor": export_actor(model)}, fenv, None, extra={"trainer": "stable-baselines3 PPO", "timesteps": args.timesteps})
    if args.save_zip:
        model.save(out.with_suffix(".zip"))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
