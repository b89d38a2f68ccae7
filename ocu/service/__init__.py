"""The running ground station: plan book, event log, fleet link and Algorithm 1."""
