"""The shipped weights of the neural recognizer (package data): ``recognizer.pt``, written by
``dentnav train recognizer --out navigation/neural/weights/recognizer.pt --seed 0`` and read by
:func:`navigation.neural.modelfile.load_weights`."""
