"""Speech -> gesture: BVH and audio data layer, the BiLSTM model, training, inference, metrics and stimuli.

`python -m generator --help` lists the commands. Nothing here imports flask; `study` never imports this
package at run time: the two meet through the stimulus manifest (docs/manifest.md).
"""

__version__ = "0.1.0"
