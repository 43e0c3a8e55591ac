"""Sweeps: a grid of runs from a YAML spec (:mod:`reedrl.sweeps.spec`), run locally or on a
Ray cluster (:mod:`reedrl.sweeps.backends`, :mod:`reedrl.sweeps.runner`)."""
