"""Simulated studies with known effects, one module per protocol, in the ratings export's layout.

analysis/simulate.py (`python -m analysis simulate`) writes them with their data dictionary.
"""
