"""Models: the GMTI measurement model with biases (paper Eq. 6-7) and the OU bias dynamics (Eq. 8-10)."""
