"""The Tk front end: the operator's and the participant's windows (built in the GUI issue)."""
