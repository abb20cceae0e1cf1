"""Synthetic experiments: exact tractions, images and ground truth from simulated tissues."""
