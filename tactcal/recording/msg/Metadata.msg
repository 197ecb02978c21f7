# Recorder facts, then the run's metadata (profiles, version, arguments, seed).
string json              # one JSON object
