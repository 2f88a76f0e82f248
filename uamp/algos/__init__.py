"""Policies: the rule-based baselines and (later) the learners, behind one interface."""
