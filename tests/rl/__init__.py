"""Tests of rwmu_rl."""
