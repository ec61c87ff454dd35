"""Devices (rank 2 of the shell), one package per device as PsychoPy's ``hardware/``:

- `inputs`: the participant's button (`inputs.base`: the source interface and the simulated
  participant and patient; `inputs.buttons`: keyboard and slider; `inputs.serial`: the handheld
  potentiometer on a serial board, the only home of pyserial);
- `audio`: the beeps heard (`audio._base` plus one module per backend; sounddevice and
  simpleaudio are imported only by their backend modules).
"""
