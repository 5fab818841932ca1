"""The checker: one obligation per assumption of the paper (placeholder until the checker lands)."""
