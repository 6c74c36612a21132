"""Estimation on the model: maximum-likelihood identification, identifiability,
observability indices and pose selection, residuals of a fixed geometry. Imports the model."""
