"""Preoperative data and its rules: errors, rigid transforms, implant plans, CT, the patient
case and its procedure, trajectories.  The lowest layer: imports nothing from
``navigation`` or ``robot``."""
