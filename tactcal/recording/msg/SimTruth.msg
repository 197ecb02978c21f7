# SIMULATION TRUTH: for reports only, never an estimator input.
string json              # one JSON object
