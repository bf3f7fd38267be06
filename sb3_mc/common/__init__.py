"""Building blocks shared by the Monte Carlo algorithms."""
