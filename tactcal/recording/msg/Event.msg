# A phase start or end, a warning, a fault, a result.
float64 host_time        # s, the run's clock
string kind
string text
string data_json         # a JSON object, or empty
