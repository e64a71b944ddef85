"""The 6-DOF GraspNet-style networks: a PointNet++ encoder, a conditional VAE over grasps and an evaluator.

Frames and units. The networks work in the cloud's *canonical frame*: origin at the centroid of the object
cloud, z the up-normal of the support (gravity), x the horizontal direction from the camera to the object,
coordinates divided by ``SCALE`` (m). Grasps there are ``(R (3, 3), t (3,), width)``: the grasp frame's axes
(x closing, z approach), the gripper base's position (canonical units) and the opening divided by the
gripper's maximum width.

Shapes: P cloud points (``ModelConfig.points``), S1/S2 centres of the two set-abstraction levels, L latent
dimensions. Everything here is for one cloud and one grasp; ``jax.vmap`` batches.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from .pointnet2 import GlobalAbstraction, SetAbstraction, SharedMLP

SCALE = 0.05  # m per canonical unit: the paper's objects are 3-12 cm, i.e. 0.6-2.4 units
SCENE_RADIUS = 0.15  # m: the scene points a model with ModelConfig.scene_points sees lie this close to the object


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Sizes of the networks (saved with the weights). points: P; centres/neighbours/radii (m) of the two
    set-abstraction levels; features: their output channels and the global feature's; latent: L; hidden:
    width of the VAE and evaluator heads; evaluator: width of the evaluator's per-centre layers (it runs
    once per grasp, so it is kept narrow); scene_points: Q scene points within ``SCENE_RADIUS`` of the object
    (the support, the neighbours, the object itself) encoded with the object's P, each point flagged (1: the
    object's, 0: the scene's), so that what lies around shapes the proposals and the evaluator (0: the object
    alone, as the shipped weights); seat_head: a head that predicts, per grasp, how deep the object should sit
    between the pads (``GraspNet.seat_depth``)."""

    points: int = 1024
    centres: tuple[int, int] = (128, 32)
    neighbours: tuple[int, int] = (32, 16)
    radii: tuple[float, float] = (0.02, 0.04)
    features: tuple[int, int, int] = (64, 128, 256)
    latent: int = 4
    hidden: int = 256
    evaluator: int = 64
    scene_points: int = 0
    seat_head: bool = False


class CloudFeatures(NamedTuple):
    """centres (S2, 3) canonical units; local (S2, C2) their features; whole (C3,) the global feature."""

    centres: jax.Array
    local: jax.Array
    whole: jax.Array


class _Head(eqx.Module):
    """MLP with ReLU between layers and a linear output."""

    hidden: SharedMLP
    out: eqx.nn.Linear

    def __init__(self, sizes, key):
        k1, k2 = jax.random.split(key)
        self.hidden = SharedMLP(sizes[:-1], k1)
        self.out = eqx.nn.Linear(sizes[-2], sizes[-1], key=k2)

    def __call__(self, x):
        return self.out(self.hidden(x))


def grasp_vector(R, t, width):
    """The VAE's input encoding of a grasp: ``(10,)`` = t, approach z, closing x, width (normalised)."""
    return jnp.concatenate([t, R[:, 2], R[:, 0], jnp.atleast_1d(width)])


def grasp_from_vector(v):
    """The decoder's ``(10,)`` output as ``(R (3, 3), t (3,), width)``: Gram-Schmidt on the approach and
    closing vectors, width squashed into (0, 1)."""
    z = v[3:6] / jnp.maximum(jnp.linalg.norm(v[3:6]), 1e-6)
    x = v[6:9] - jnp.dot(v[6:9], z) * z
    x = x / jnp.maximum(jnp.linalg.norm(x), 1e-6)
    return jnp.stack([x, jnp.cross(z, x), z], axis=1), v[:3], jax.nn.sigmoid(v[9])


class GraspNet(eqx.Module):
    """Encoder (``encode``), VAE posterior and decoder (``posterior``, ``decode``) and evaluator
    (``evaluate``), sharing one encoding of the cloud."""

    sa1: SetAbstraction
    sa2: SetAbstraction
    whole: GlobalAbstraction
    posterior_mlp: _Head
    decoder_mlp: _Head
    eval_points: eqx.nn.Linear
    eval_features: eqx.nn.Linear
    eval_local: SharedMLP
    eval_head: _Head
    seat_head: _Head | None
    config: ModelConfig = eqx.field(static=True)

    def __init__(self, config: ModelConfig, key):
        c = config
        keys = jax.random.split(key, 10)
        r1, r2 = (r / SCALE for r in c.radii)
        f1, f2, f3 = c.features
        self.sa1 = SetAbstraction(c.centres[0], c.neighbours[0], r1, 1 if c.scene_points else 0, (32, f1), keys[0])
        self.sa2 = SetAbstraction(c.centres[1], c.neighbours[1], r2, f1, (f2, f2), keys[1])
        self.whole = GlobalAbstraction(f2, (f3, f3), keys[2])
        self.posterior_mlp = _Head((f3 + 10, c.hidden, c.hidden, 2 * c.latent), keys[3])
        self.decoder_mlp = _Head((f3 + c.latent, c.hidden, c.hidden, 10), keys[4])
        e = c.evaluator
        self.eval_points = eqx.nn.Linear(3, e, key=keys[5])
        self.eval_features = eqx.nn.Linear(f2, e, use_bias=False, key=keys[6])
        self.eval_local = SharedMLP((e, e), keys[7])
        self.eval_head = _Head((f3 + e + 1, c.hidden, 1), keys[8])
        self.seat_head = _Head((f3 + e + 1, c.hidden, 1), keys[9]) if c.seat_head else None
        self.config = config

    def encode(self, points, scene=None) -> CloudFeatures:
        """``points (P, 3)`` canonical units (and, with ``config.scene_points`` Q > 0, ``scene (Q, 3)``, the
        scene around them) -> ``CloudFeatures``."""
        if self.config.scene_points:
            if scene is None or scene.shape != (self.config.scene_points, 3):
                raise ValueError(f"scene: expected ({self.config.scene_points}, 3) canonical units, got "
                                 f"{None if scene is None else scene.shape}")
            flags = jnp.concatenate([jnp.ones(points.shape[0]), jnp.zeros(scene.shape[0])])[:, None]
            c1, f1 = self.sa1(jnp.concatenate([points, scene]), flags.astype(points.dtype))
        else:
            c1, f1 = self.sa1(points)
        c2, f2 = self.sa2(c1, f1)
        return CloudFeatures(c2, f2, self.whole(c2, f2))

    def posterior(self, features: CloudFeatures, R, t, width):
        """q(latent | cloud, grasp): ``(mean (L,), log variance (L,))``."""
        out = self.posterior_mlp(jnp.concatenate([features.whole, grasp_vector(R, t, width)]))
        return out[: self.config.latent], out[self.config.latent:]

    def decode(self, features: CloudFeatures, latent):
        """p(grasp | cloud, latent): ``(R, t, width)`` (see ``grasp_from_vector``)."""
        return grasp_from_vector(self.decoder_mlp(jnp.concatenate([features.whole, latent])))

    def _grasp_view(self, features: CloudFeatures, R, t, width):
        """``(C3 + E + 1,)``: the S2 centres seen from the grasp frame (with their features) pooled, joined to
        the global feature and the width: what the evaluator and the seat head read."""
        seen = (features.centres - t) @ R  # (S2, 3): R^T (p - t) for every centre
        hidden = jax.nn.relu(seen @ self.eval_points.weight.T + self.eval_points.bias
                             + features.local @ self.eval_features.weight.T)
        pooled = jnp.max(self.eval_local(hidden), axis=0)
        return jnp.concatenate([features.whole, pooled, jnp.atleast_1d(width)])

    def evaluate(self, features: CloudFeatures, R, t, width):
        """Success logit of the grasp ``(R, t, width)`` on the cloud."""
        return self.eval_head(self._grasp_view(features, R, t, width))[0]

    def seat_depth(self, features: CloudFeatures, R, t, width):
        """How far (canonical units) past the cloud's nearest point between the fingers the pads' centre of
        the grasp ``(R, t, width)`` should lie (``frames.between_pads``); read from the grasp's view, so a
        grasp shifted along its approach gets the same answer. Needs ``config.seat_head``."""
        return self.seat_head(self._grasp_view(features, R, t, width))[0]


def with_seat_head(model: GraspNet, key) -> GraspNet:
    """``model`` with a fresh seat head added (its other arrays unchanged); a model that has one is returned."""
    if model.seat_head is not None:
        return model
    grown = GraspNet(dataclasses.replace(model.config, seat_head=True), key)
    names = [f.name for f in dataclasses.fields(GraspNet) if f.name not in ("seat_head", "config")]
    return eqx.tree_at(lambda m: [getattr(m, n) for n in names], grown, [getattr(model, n) for n in names])
