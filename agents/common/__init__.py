"""Pieces every algorithm shares: observation spec, batch, weights export, OU noise,
soft updates, layers, balanced sampling, schedules, optimiser helpers."""
