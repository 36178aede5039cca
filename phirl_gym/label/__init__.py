"""Progress labelling by people: ``phirl label``, a local web page over one dataset.

:mod:`~phirl_gym.label.store` holds the demos to label and writes the annotation file,
:mod:`~phirl_gym.label.frames` replays and renders their states, :mod:`~phirl_gym.label.curves` evaluates a
run's learned reward along them, :mod:`~phirl_gym.label.server` is the FastAPI app and
:mod:`~phirl_gym.label.launch` starts it. The page itself is plain HTML and JavaScript in ``static/``.
"""

from phirl_gym.label.launch import serve

__all__ = ["serve"]
