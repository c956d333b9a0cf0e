"""The mission: the end-to-end pipeline, landing on the moving UGV, and the report."""
