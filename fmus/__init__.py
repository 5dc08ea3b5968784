"""Thin pythonfmu adapters over `parafoil_cosim.models`, and their build."""
