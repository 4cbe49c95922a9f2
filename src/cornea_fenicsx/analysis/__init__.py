"""What the results mean: corneal optics (keratometry, power maps), pachymetry, the clinical
report, the discretisation error model and the analytic verification references."""
