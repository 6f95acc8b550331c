"""Simulator suites on robosuite/MuJoCo: LIBERO tasks, scripted experts, E_aug perturbation."""
