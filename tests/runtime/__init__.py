"""Tests of foreco.runtime."""
