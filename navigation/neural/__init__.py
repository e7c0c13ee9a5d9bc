"""Neural marker recognition (paper III.B.2.b) and the monocular fallback.

The paper recognises its T, L and Seven patterns and their rotation with a rotation-invariant
neural network trained on 2-D images of the patterns rotated in 1° steps (Fig. 9), beside the
geometric "physical method".  Here:

- :mod:`.dataset` — training data from the camera model (Fig. 9 grid + random poses, noise,
  hidden LEDs, strays), :mod:`.samples` — its labelled cluster batches and the marker table,
  :mod:`.features` — the view-normalised 2-D input;
- :mod:`.model` — the set network, invariant to in-image rotation by construction;
- :mod:`.train`, :mod:`.modelfile`, :mod:`.evaluate` — deterministic CPU training, versioned
  weights files, the network's own figures;
- :mod:`.clusters`, :mod:`.recognizer` — one camera's blobs → marker candidates with LED labels,
  :mod:`.candidates` — one cluster's reading (network run, LED assignment);
  :mod:`.npnet` — the network's inference in numpy (torch only to read weights and to train),
  :mod:`.framecache` — one frame's memo of network readings and checks, :mod:`.refine` — the
  pruned LED-assignment search;
- :mod:`.identify` — ``recognizer="neural"`` in stereo (network proposals, SVD check);
- :mod:`.monocular` — one camera only: pose, status ``monocular``, by the PnP of :mod:`.pnp`
  (seeds, planar flip, network prior, expected depth error);
- :mod:`.congruence`, :mod:`.ambiguity` — the views no recognizer can tell apart (in 3-D;
  from one camera, within the noise);
- :mod:`.bench` — neural vs geometric on the same held-out frames.

torch is an optional dependency (``pip install 'dentnav[neural]'``); it is imported only by the
modules that run the network, which raise :class:`planning.errors.DeviceError` without it.
Nothing here is imported by ``navigation`` itself unless asked for (the tracker does so only with
``recognizer="neural"`` or ``monocular=True``).
"""
