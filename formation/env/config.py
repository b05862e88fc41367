"""Static configuration of an environment: action mode, episode length and the
reward's weights (``docs/env.md``).

Everything here is a frozen, hashable dataclass of Python values, so an
environment built from it can key a ``jit`` cache and be branched on with
Python ``if``. No arrays.
"""

from __future__ import annotations

import dataclasses

#: The three ways an agent can act (``docs/env.md``, "Action modes").
#:
#: * ``"wrench"``: ``(3,)`` in ``[-1, 1]``, a body wrench as a fraction of the
#:   per-axis reach of the thrusters, through allocation and PWM (default);
#: * ``"duty"``: ``(N,)`` in ``[0, 1]``, each thruster's PWM duty cycle;
#: * ``"motion"``: ``Discrete(7)``, the paper's directed motions
#:   (``formation.thrusters.MOTION_NAMES``) and ``6`` = all off.
ACTION_MODES = ("wrench", "duty", "motion")


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Weights of the per-agent reward (``docs/env.md``, "Rewards").

    ``r_i = task * task_reward_i + progress * (phi_i(t+1) - phi_i(t))
    + success_bonus * [phase succeeded] - failure_penalty * [phase failed]
    - agent_failure_penalty * [i grounded or lost this step]
    - air_cost_per_g * air_used_g_i - contact_cost * contacts_i
    - edge_cost * edge_hits_i - impact_cost_per_m_s * impact_speed_i``

    with ``phi_i = -|p_i - p_ref_i|`` (m), the distance to the agent's
    reference position of the current phase (zero for non-participants), and
    the cost quantities of :func:`formation.env.costs.step_costs`. The cost
    weights are priced against the task reward (about ``-error/tolerance``
    per step) and the air budget; ``docs/env.md`` ("Rewards") gives the reasoning.

    Attributes:
        task: weight of the scenario task's own shaped reward (``TaskStep.reward``).
        progress: weight of the potential-based distance shaping, per m of progress.
        success_bonus: paid to every agent at the step a phase succeeds.
        failure_penalty: taken from every agent at the step a phase fails.
        agent_failure_penalty: taken from an agent at the step it grounds or is lost.
        air_cost_per_g: cost of each gram of air the agent drew (bearings and
            thrusters). A full-reach wrench for a 0.5 s step draws about
            1.6 g and floating alone about 0.08 g (measured on rendezvous_v1,
            ``docs/env.md``), so 0.5/g prices a full-on step at about a quarter
            of a step of a typical task error, and 160 g of wasted air at more
            than the whole classical return of rendezvous_v1.
        contact_cost: per contact event (a slider-slider touch that begins; the
            sweep's ``contact_events``).
        edge_cost: per edge event (a bumper touch that begins; ``edge_events``).
        impact_cost_per_m_s: per m/s of the step's hardest impact speed
            (:mod:`formation.env.costs`); 10 makes a 0.1 m/s bump cost as much
            as one contact event.
    """

    task: float = 1.0
    progress: float = 1.0
    success_bonus: float = 10.0
    failure_penalty: float = 5.0
    agent_failure_penalty: float = 5.0
    air_cost_per_g: float = 0.5
    contact_cost: float = 1.0
    edge_cost: float = 1.0
    impact_cost_per_m_s: float = 10.0


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """How the scenario is presented to a learner.

    Attributes:
        action_mode: one of :data:`ACTION_MODES`.
        max_steps: truncation after this many control steps (``None``: the
            scenario's ``duration_s / control_dt_s``).
        reward: the reward's weights.
        dtype: ``"float32"`` (default) or ``"float64"`` for the simulation.
    """

    action_mode: str = "wrench"
    max_steps: int | None = None
    reward: RewardConfig = RewardConfig()
    dtype: str = "float32"

    def __post_init__(self) -> None:
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        if self.max_steps is not None and not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise ValueError(f"max_steps must be a positive int or None, got {self.max_steps!r}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64', got {self.dtype!r}")


def make_config(**options) -> EnvConfig:
    """An :class:`EnvConfig` from flat keyword options.

    Accepts the fields of :class:`EnvConfig` and, by name, those of
    :class:`RewardConfig` (e.g. ``air_cost_per_g=0.1``), or ``reward=`` a
    ``RewardConfig`` or a dict of its fields.

    Raises:
        ValueError: on an unknown option.
    """
    env_fields = {f.name for f in dataclasses.fields(EnvConfig)}
    reward_fields = {f.name for f in dataclasses.fields(RewardConfig)}
    env_kw, reward_kw = {}, {}
    for name, value in options.items():
        if name == "reward":
            if isinstance(value, dict):
                reward_kw.update(value)
            elif isinstance(value, RewardConfig):
                reward_kw.update(dataclasses.asdict(value))
            else:
                raise ValueError(f"reward must be a RewardConfig or a dict, got {type(value).__name__}")
        elif name in env_fields:
            env_kw[name] = value
        elif name in reward_fields:
            reward_kw[name] = value
        else:
            known = sorted(env_fields | reward_fields)
            raise ValueError(f"unknown environment option {name!r}; known: {known}")
    bad = set(reward_kw) - reward_fields
    if bad:
        raise ValueError(f"unknown reward weights {sorted(bad)}; known: {sorted(reward_fields)}")
    reward = RewardConfig(**{k: float(v) for k, v in reward_kw.items()})
    return EnvConfig(**env_kw, reward=reward)
