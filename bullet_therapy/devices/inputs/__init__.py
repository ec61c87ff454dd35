"""The participant's button: one intensity in [0, 1] per sample, whatever presses it
(`base.InputSource`; `base.SimInput`, `base.PatientInput`; `buttons`; `serial`)."""
