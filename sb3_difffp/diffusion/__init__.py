"""
The diffusion policy: everything DiffusionQL, QSM and the distilled average share to act with a denoising chain and to
learn it.

- :mod:`~sb3_difffp.diffusion.ddpm`: the noise schedules, the ancestral sampler and the denoising loss (Ho et al.
  2020) over actions in SB3's normalised action scale [-1, 1];
- :mod:`~sb3_difffp.diffusion.denoiser`: the noise predictor ``eps_theta(a_t, t, s)`` and its time embedding;
- :mod:`~sb3_difffp.diffusion.actor` and :mod:`~sb3_difffp.diffusion.policies`: the actor and the actor-critic policy
  with SB3's interface (``policy.actor``, ``policy.critic``, their targets);
- :mod:`~sb3_difffp.diffusion.critics`: the twin Q networks evaluated as one stacked module;
- :mod:`~sb3_difffp.diffusion.buffers`: the replay buffers with the second, rewritable store of refined actions;
- :mod:`~sb3_difffp.diffusion.off_policy`: the SB3 off-policy algorithm both diffusion learners build on;
- :mod:`~sb3_difffp.diffusion.stacking`: several members of a pool acting in one chain;
- :mod:`~sb3_difffp.diffusion.entropy`: the policy's entropy estimated from its samples, and a temperature tuned to a
  target entropy;
- :mod:`~sb3_difffp.diffusion.layers` and :mod:`~sb3_difffp.diffusion.observation_noise`: the chain's layers called as
  functions, and the seeded start of a deterministic action.

The package's utilities (files, checks, progress, threads) stay in :mod:`sb3_difffp.common`.
"""
