"""Fitting (pure): the energy model's parameters, the M-index limits and the switch energies from
prepared observations, the model structure the data can tell apart, and the fit's outcomes."""
