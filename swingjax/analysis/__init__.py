"""Figures of rollouts: metrics (envelope, tau, FFT peak, convergence), per-rollout evaluation, observer tracking, the linear lean-loop model."""
