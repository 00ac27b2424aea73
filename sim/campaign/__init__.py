"""The autonomy campaign (issue 25): randomized simulated missions, drawn, run and reported."""
