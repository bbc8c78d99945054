"""Tests of the results service (service/)."""
