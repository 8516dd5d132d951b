"""What every case of the hostile suites must stay within."""

PEAK_LIMIT_MB = 300.0  # the hostile-input issues' bound: a refusal never needs more than this
