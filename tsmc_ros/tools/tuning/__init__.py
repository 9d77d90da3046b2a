"""Equal-budget tuning of the controllers' free choices (Optuna) and the held-out verdict."""
