"""Reinforcement learning in Brax: an SB3 VecEnv, behaviour cloning from planned demonstrations, training, evaluation."""
