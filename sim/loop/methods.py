"""Skill-learning methods the experiment compares, by name (a condition's ``method``).

:data:`METHODS` maps a name to a function ``(ds, seed) -> skill``: ``ds`` a session's
demonstration set (:mod:`cuebench.models.common.data`), ``seed`` the session's seed
(:func:`cuebench.sim.teacher.sessions.seeds` derives the model's stream from it). The skill has
``generalize(poses, priors=..., alpha=..., cov_scale=...)`` returning a
:class:`cuebench.models.mixtures.skill.Generalization` with a hand path ``mean`` (T, 3), its ``cov``
(T, 3, 3) and the channels ``gripper`` and ``elevation`` (T,), which is everything
:func:`cuebench.sim.loop.reproduce.plan` executes (the same IK, servo and physics for every
method). A method learns from the demonstrations only, never from the simulator.

* ``paper``: the paper's object-frame GMM/GMR (:func:`cuebench.sim.loop.reproduce.learn`).
* ``tpgmm``: TP-GMM/GMR (:class:`cuebench.models.mixtures.tpgmm.TPGMMSkill`) with the settings below
  (K 2-10 by BIC, ``reg_covar`` 1e-6, the cylinder and cube frames, the frames' product given time).
* ``promp``, ``promp-via``, ``promp-oracle``, ``dmp``: the movement-primitive peers of
  :mod:`cuebench.models.mixtures.primitives` with their development-chosen defaults (``promp-oracle`` is
  told which object matters at which event: an upper bound, never a peer). They take no cue priors.

A new method is one more entry: a function of ``(ds, seed)``. Methods other than ``paper``
take cue priors only as a covariance scale per (object, time) (``priors="bayes"`` with a cue
model whose factor depends on the cues alone, see :class:`cuebench.sim.loop.experiment.Condition`).
"""
from __future__ import annotations

import xarray as xr
from cuebench.models.mixtures.primitives import SKILLS as PRIMITIVES
from cuebench.models.mixtures.primitives import make_skill
from cuebench.models.mixtures.tpgmm import TPGMMSkill
from cuebench.sim.loop.reproduce import CHANNELS, learn, with_elevation
from cuebench.sim.loop.run_cache import memo_fit
from cuebench.sim.teacher.sessions import seeds

#: TP-GMM's candidate component numbers (BIC picks among them). Chosen on development sessions
#: (:func:`cuebench.sim.loop.protocol.compare_tpgmm_settings`; what it measured is recorded beside
#: ``TPGMM_CHOICE`` in :mod:`cuebench.sim.loop.protocol`, and a test keeps the two equal).
TPGMM_K_RANGE = range(2, 11)
#: EM's covariance regularisation for TP-GMM (scikit-learn's ``reg_covar``), chosen with the K range.
TPGMM_REG_COVAR = 1e-6
#: Whether TP-GMM adds the fixed start frame (the hand's mean demonstrated start), chosen with the K range.
TPGMM_START_FRAME = False
#: How TP-GMM multiplies each component's frames (:data:`cuebench.models.mixtures.tpgmm.PRODUCTS`): given time,
#: chosen on development sessions after the settings (``TPGMM_PRODUCT_CHOICE`` in :mod:`cuebench.sim.loop.protocol`).
TPGMM_PRODUCT = "given-time"


def model_seed(seed: int) -> int:
    """The model stream of a session's seed, as EM's ``random_state`` (the paper's method uses the same)."""
    return seeds(int(seed))["model"] % (2 ** 31)


def learn_paper(ds: xr.Dataset, seed: int):
    """The paper's method (Sec. II-B): per-object-frame GMM/GMR, fused by the product of Gaussians."""
    return learn(ds, random_state=model_seed(seed))


def learn_tpgmm(ds: xr.Dataset, seed: int, *, k_range=None, reg_covar: float | None = None,
                start_frame: bool | None = None, product: str | None = None) -> TPGMMSkill:
    """TP-GMM/GMR over the cylinder and cube frames (and the start frame when chosen), GMR channels.

    ``k_range``, ``reg_covar``, ``start_frame``, ``product`` default to :data:`TPGMM_K_RANGE`,
    :data:`TPGMM_REG_COVAR`, :data:`TPGMM_START_FRAME`, :data:`TPGMM_PRODUCT` (development
    comparisons pass others).
    """
    return TPGMMSkill(k_range=TPGMM_K_RANGE if k_range is None else k_range,
                      reg_covar=TPGMM_REG_COVAR if reg_covar is None else float(reg_covar),
                      start_frame=TPGMM_START_FRAME if start_frame is None else bool(start_frame),
                      product=TPGMM_PRODUCT if product is None else product,
                      channels=CHANNELS, random_state=model_seed(seed), gmm_fit=memo_fit).fit(with_elevation(ds))


def primitive_learner(name: str):
    """``(ds, seed) -> skill`` for the movement-primitive peer ``name`` (its default hyperparameters).

    The primitives' fits draw no random numbers, so the session's seed is not used.
    """
    def learn_primitive(ds: xr.Dataset, seed: int):
        return make_skill(name).fit(with_elevation(ds))
    learn_primitive.__name__ = f"learn_{name.replace('-', '_')}"
    return learn_primitive


#: name -> ``(ds, seed) -> skill`` (module docstring). Other peers register here.
METHODS = {"paper": learn_paper, "tpgmm": learn_tpgmm, **{n: primitive_learner(n) for n in PRIMITIVES}}
#: Methods whose skill takes a covariance scale per (object, time) (``generalize(..., cov_scale=)``),
#: so a cue model's factor can act on them; the primitives have no per-object covariances.
SCALABLE = ("paper", "tpgmm")
