"""Grasp recognition from forearm sEMG (paper Sec. II-B): loader, features, model, bench, service."""
