"""A run's analysis: report sections, fits, figures."""
