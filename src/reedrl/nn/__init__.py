from reedrl.nn.ensemble import EnsembleLinear, EnsembleMLP

__all__ = ["EnsembleLinear", "EnsembleMLP"]
