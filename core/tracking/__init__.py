"""Tracking: assignment, association, track management and the measurement-driven GNN / MHT."""
