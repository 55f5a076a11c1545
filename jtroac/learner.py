"""SAC's learner (Haarnoja et al. 2018/2019, as in the official OAC code): one update step,
composed of the losses of `jtroac.losses`.

A critic ensemble (twin critics by default) with Polyak targets; the critic target from the
target ensemble's lower bound `Q_LB = mean + beta_LB std` shared by all members (beta_LB = -1
with two critics is clipped double-Q), or each member's from its own target network
(`independent_targets`, as MSG); a tanh-Gaussian actor trained on the current ensemble's Q_LB,
and automatic temperature with target entropy -|A|. Shared unchanged by SAC, OAC and TROAC.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jtroac import losses
from jtroac.hparams import HParams
from jtroac.networks import NUM_CRITICS, Actor, Critic, confidence_bound, ensemble_spread, tanh_gaussian_sample


class Networks(NamedTuple):
    actor: Actor
    critic: Critic


def make_networks(hidden: Sequence[int], action_size: int, critics: int = NUM_CRITICS) -> Networks:
    return Networks(actor=Actor(tuple(hidden), action_size), critic=Critic(tuple(hidden), critics))


class Batch(NamedTuple):
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array


@struct.dataclass
class Learner:
    actor_params: dict
    critic_params: dict
    target_critic_params: dict
    log_temperature: jax.Array
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    temperature_opt: optax.OptState


class Losses(NamedTuple):
    critic: jax.Array
    actor: jax.Array
    temperature_loss: jax.Array
    entropy: jax.Array  # -E[log pi(a|s)] over the batch
    temperature: jax.Array  # the temperature this step used
    critic_spread: jax.Array  # the ensemble's mean std at the batch's (s, a)
    td_calibration: jax.Array  # the batch's correlation of that std with |TD error| of the ensemble's mean


def _adam(learning_rate):
    # inject_hyperparams keeps the rate in the optimiser state: a traced, vmappable leaf.
    return optax.inject_hyperparams(optax.adam)(learning_rate=learning_rate)


def init(key, nets: Networks, hp: HParams, observation_size: int, action_size: int) -> Learner:
    k_actor, k_critic = jax.random.split(key)
    obs = jnp.zeros((observation_size,))
    act = jnp.zeros((action_size,))
    actor_params = nets.actor.init(k_actor, obs)
    critic_params = nets.critic.init(k_critic, obs, act)
    log_temperature = jnp.float32(0.0)  # temperature 1, as the official code
    return Learner(
        actor_params=actor_params,
        critic_params=critic_params,
        target_critic_params=critic_params,
        log_temperature=log_temperature,
        actor_opt=_adam(hp.lr_actor).init(actor_params),
        critic_opt=_adam(hp.lr_critic).init(critic_params),
        temperature_opt=_adam(hp.lr_temperature).init(log_temperature),
    )


def critic_target(nets: Networks, learner: Learner, batch: Batch, key, hp: HParams, temperature):
    """The TD targets of `losses.critic_target`, one per critic [B, N], with a' ~ pi(s'): the
    target ensemble's Q_LB for every member (shared), or each member's own target network's Q
    (hp.independent_targets, MSG: no member bootstraps from another's estimate)."""
    mu, std = nets.actor.apply(learner.actor_params, batch.next_obs)
    next_action, next_log_prob = tanh_gaussian_sample(key, mu, std)
    q_next = nets.critic.apply(learner.target_critic_params, batch.next_obs, next_action)  # [B, N]
    next_q = jnp.where(hp.independent_targets, q_next, confidence_bound(q_next, hp.beta_lb)[:, None])
    return losses.critic_target(batch.reward[:, None], batch.terminated[:, None], next_q, next_log_prob[:, None],
                                temperature, hp.gamma, hp.reward_scale)


def _adam_step(adam, grads, opt_state, params):
    updates, opt_state = adam.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def update(nets: Networks, learner: Learner, batch: Batch, key, hp: HParams) -> tuple[Learner, Losses]:
    """One gradient step of temperature, critics and actor on one batch, then the Polyak step.

    As in the official OAC code, the temperature steps first and its new value enters this
    step's actor loss and critic target; the critic and actor losses use the critics and the
    actor from before this step."""
    k_target, k_actor = jax.random.split(key)

    def actor_terms(params):
        mu, std = nets.actor.apply(params, batch.obs)
        action, log_prob = tanh_gaussian_sample(k_actor, mu, std)
        q = nets.critic.apply(learner.critic_params, batch.obs, action)
        return log_prob, confidence_bound(q, hp.beta_lb)

    # One forward pass of the actor serves the temperature loss and, through its pullback once
    # the new temperature is known, the actor's gradient.
    (log_prob, q_actor), actor_pullback = jax.vjp(actor_terms, learner.actor_params)

    target_entropy = -float(nets.actor.action_size)
    loss_temperature, temperature_grad = jax.value_and_grad(losses.temperature_loss)(
        learner.log_temperature, log_prob, target_entropy)
    log_temperature, temperature_opt = _adam_step(
        _adam(hp.lr_temperature), temperature_grad, learner.temperature_opt, learner.log_temperature
    )
    temperature = jax.lax.stop_gradient(jnp.exp(log_temperature))

    loss_actor, actor_cotangents = jax.value_and_grad(losses.actor_loss, argnums=(0, 1))(log_prob, q_actor, temperature)
    (actor_grads,) = actor_pullback(actor_cotangents)

    target = critic_target(nets, learner, batch, k_target, hp, temperature)

    def critic_loss(params):
        q = nets.critic.apply(params, batch.obs, batch.action)
        return losses.critic_loss(q, target), q

    (loss_critic, q_data), critic_grads = jax.value_and_grad(critic_loss, has_aux=True)(learner.critic_params)
    losses_of_step = Losses(critic=loss_critic, actor=loss_actor, temperature_loss=loss_temperature,
                            entropy=-jnp.mean(log_prob), temperature=temperature, **ensemble_calibration(q_data, target))
    return apply_gradients(learner, hp, actor_grads, critic_grads, log_temperature, temperature_opt), losses_of_step


def ensemble_calibration(q_data, target) -> dict:
    """Is the ensemble's disagreement where its error is? Its std at the batch's (s, a), and that
    std's correlation with the TD error of its mean: Losses' critic_spread and td_calibration."""
    spread = ensemble_spread(q_data)
    td_error = jnp.abs(jnp.mean(target, axis=-1) - jnp.mean(q_data, axis=-1))
    return {"critic_spread": jnp.mean(spread), "td_calibration": losses.batch_correlation(spread, td_error)}


def apply_gradients(learner: Learner, hp: HParams, actor_grads, critic_grads, log_temperature,
                    temperature_opt) -> Learner:
    """The Adam steps of actor and critics, the temperature already stepped, then the Polyak step."""
    actor_params, actor_opt = _adam_step(_adam(hp.lr_actor), actor_grads, learner.actor_opt, learner.actor_params)
    critic_params, critic_opt = _adam_step(_adam(hp.lr_critic), critic_grads, learner.critic_opt,
                                           learner.critic_params)
    return Learner(
        actor_params=actor_params,
        critic_params=critic_params,
        target_critic_params=optax.incremental_update(critic_params, learner.target_critic_params, hp.tau),
        log_temperature=log_temperature,
        actor_opt=actor_opt,
        critic_opt=critic_opt,
        temperature_opt=temperature_opt,
    )


def _members(critic_params):
    """The ensemble's per-member parameters, stacked on a leading axis (nn.vmap's layout)."""
    return critic_params["params"]["VmapMLP_0"]


def fused_critics(nets: Networks, blocks):
    """Q of several (parameters, observation, action) blocks in one batched pass over all their
    ensemble members: blocks [(critic_params, obs [B, O], action [B, A])] -> [Q [B, N] per block].
    One chain of batched matmuls where the blocks' separate calls would launch one chain each."""
    from jtroac.networks import MLP

    size = nets.critic.size
    params = jax.tree_util.tree_map(lambda *leaves: jnp.concatenate(leaves), *[_members(p) for p, _, _ in blocks])
    inputs = jnp.concatenate([jnp.broadcast_to(jnp.concatenate([o, a], axis=-1), (size,) + o.shape[:-1]
                                               + (o.shape[-1] + a.shape[-1],)) for _, o, a in blocks])
    member = MLP(nets.critic.hidden, 1)
    q = jax.vmap(lambda p, x: member.apply({"params": p}, x)[..., 0])(params, inputs)  # [blocks * N, B]
    return [q[i * size:(i + 1) * size].T for i in range(len(blocks))]


def update_fused(nets: Networks, learner: Learner, batch: Batch, key, hp: HParams) -> tuple[Learner, Losses]:
    """`update` in fewer kernels, the same maths: one actor forward over the batch's observations
    and next observations together, one batched critic forward over the three uses of the
    ensemble (the current critics at the policy's actions for the actor's loss, the target
    critics at the next actions for the target, the current critics at the batch's actions for
    the critics' loss), and one backward pass for actor and critics.

    The two losses share that pass but not their gradients: the actor's loss sees the critics
    through stop_gradient, and the critics' target is held fixed, so the gradient of their sum
    with respect to (actor, critics) is each loss's gradient with respect to its own network, as
    in `update`. The same keys draw the same actions.

    Not the trainer's step: on an H200 at batch 256 it is 0.96x `update`'s speed for one agent and
    0.83x for 15 (docs/benchmarks.md, section 6); experiments/bench.py --parts learner times both."""
    k_target, k_actor = jax.random.split(key)
    target_entropy = -float(nets.actor.action_size)
    size = batch.obs.shape[0]

    def losses_of(actor_params, critic_params):
        mu, std = nets.actor.apply(actor_params, jnp.concatenate([batch.obs, batch.next_obs]))
        action, log_prob = tanh_gaussian_sample(k_actor, mu[:size], std[:size])
        next_action, next_log_prob = tanh_gaussian_sample(k_target, mu[size:], std[size:])
        # the temperature steps first, on the policy's log-probabilities as they are
        loss_temperature, temperature_grad = jax.value_and_grad(losses.temperature_loss)(
            learner.log_temperature, jax.lax.stop_gradient(log_prob), target_entropy)
        log_temperature, temperature_opt = _adam_step(
            _adam(hp.lr_temperature), temperature_grad, learner.temperature_opt, learner.log_temperature)
        temperature = jax.lax.stop_gradient(jnp.exp(log_temperature))
        q_actor, q_next, q_data = fused_critics(nets, [
            (jax.lax.stop_gradient(critic_params), batch.obs, action),
            (learner.target_critic_params, batch.next_obs, jax.lax.stop_gradient(next_action)),
            (critic_params, batch.obs, batch.action),
        ])
        next_q = jnp.where(hp.independent_targets, q_next, confidence_bound(q_next, hp.beta_lb)[:, None])
        target = jax.lax.stop_gradient(losses.critic_target(
            batch.reward[:, None], batch.terminated[:, None], next_q, next_log_prob[:, None], temperature, hp.gamma,
            hp.reward_scale))
        loss_actor = losses.actor_loss(log_prob, confidence_bound(q_actor, hp.beta_lb), temperature)
        loss_critic = losses.critic_loss(q_data, target)
        aux = (loss_actor, loss_critic, loss_temperature, log_temperature, temperature_opt, temperature, log_prob,
               q_data, target)
        return loss_actor + loss_critic, aux

    (actor_grads, critic_grads), aux = jax.grad(losses_of, argnums=(0, 1), has_aux=True)(
        learner.actor_params, learner.critic_params)
    loss_actor, loss_critic, loss_temperature, log_temperature, temperature_opt, temperature, log_prob, q_data, target = aux
    losses_of_step = Losses(critic=loss_critic, actor=loss_actor, temperature_loss=loss_temperature,
                            entropy=-jnp.mean(log_prob), temperature=temperature, **ensemble_calibration(q_data, target))
    return apply_gradients(learner, hp, actor_grads, critic_grads, log_temperature, temperature_opt), losses_of_step

