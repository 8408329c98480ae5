"""The recorder service: one MCAP file per participant, the per-trial and survey tables from it."""
