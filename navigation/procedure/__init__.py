"""The paper's 10-step procedure run on a case, driven by operator events."""
