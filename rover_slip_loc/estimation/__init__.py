"""Estimation without middleware: the estimators (METHOD §7), the message contract read by attribute, and the node's input stream."""
