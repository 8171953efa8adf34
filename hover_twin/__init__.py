"""hover_twin: a MuJoCo digital twin of the Quanser 3 DOF Hover with the paper's attitude controller."""

__version__ = "0.1.0"
