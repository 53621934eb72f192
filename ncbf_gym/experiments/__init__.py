"""The work of the commands: the paper's experiment and the feasibility maps, the
benchmark grid (local or Ray) with its metrics, report and plots, training, the speed
bench, the soak and the solver table, episode videos, and the configs and filter presets
they read. Everything here may import the parts below it; nothing below imports it."""
