"""Policy networks for stable-baselines3 (imports torch): an MLP policy with a linear path.

:class:`SkipMlpPolicy` is SB3's ``MlpPolicy`` whose action mean also sees the
observation directly: the actor's latent is ``[mlp(obs), obs]`` and the (linear) action
head reads both, so a law that is linear in the observation over most of the state
space (the sliding laws inside their boundary layers) is represented exactly by the
head, and the MLP carries only the saturation and the rest. The value network is SB3's.
"""

from __future__ import annotations

import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import MlpExtractor

__all__ = ["POLICIES", "CenterResidualPolicy", "SkipMlpExtractor", "SkipMlpPolicy"]


class SkipMlpExtractor(MlpExtractor):
    """``MlpExtractor`` whose actor latent is the MLP's output followed by its input."""

    def __init__(self, feature_dim: int, *args, **kwargs) -> None:
        super().__init__(feature_dim, *args, **kwargs)
        self.latent_dim_pi += feature_dim

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return th.cat([self.policy_net(features), features], dim=1)


class SkipMlpPolicy(ActorCriticPolicy):
    """``MlpPolicy`` with a linear path from the observation to the action mean."""

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = SkipMlpExtractor(
            self.features_dim,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            device=self.device,
        )


class CenterResidualPolicy(ActorCriticPolicy):
    """``MlpPolicy`` whose action mean is zero on the last two entries (T and J).

    For ``action_mode="residual"``: the learned correction acts on the center channels
    only; T and J keep the sliding laws' nu exactly in the deterministic policy (their
    steady errors are far more sensitive to a small bias than the reward can show).
    Exploration noise still covers every entry.
    """

    def _build(self, lr_schedule) -> None:  # noqa: ANN001 (SB3's signature)
        super()._build(lr_schedule)
        mask = th.ones(self.action_space.shape[0])
        mask[-2:] = 0.0
        self.register_buffer("action_mask", mask)

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor):  # noqa: ANN201
        mean = self.action_net(latent_pi) * self.action_mask
        return self.action_dist.proba_distribution(mean, self.log_std)


#: Policy names a config may use beyond SB3's own, and their classes.
POLICIES = {"SkipMlpPolicy": SkipMlpPolicy, "CenterResidualPolicy": CenterResidualPolicy}
