"""Policies for the ACC environments (IDM, random, constant, the paper's QP, PPO)."""
