"""Stochastic SIS epidemic: the model of docs/writing-a-plugin.md."""
