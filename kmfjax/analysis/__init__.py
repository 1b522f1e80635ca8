"""Layer 5, pure functions of episode tables: ``stats`` (Wilson intervals, quantiles, paired
comparisons), ``paper`` (the paper's numbers and our tables beside them) and ``compare`` (controllers
side by side over scenarios). Imports the layers below it only; reads no run directory.
"""
