"""Tests of the TD3 agent and its replay buffer."""
