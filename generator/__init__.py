"""Speech -> gesture: BVH and audio data layer, the BiLSTM model, training, inference, metrics and stimuli.

`python -m generator --help` lists the commands (generator/cli.py). Nothing here imports flask; `study` never
imports this package at run time: the two meet through the stimulus manifest (docs/manifest.md, contracts/).

The data flow, module by module: bvh/ (BVH files, Skeleton, Motion), audio (WAV, MFCC), rotations and
kinematics (conversions, resampling, FK); dataset, split, dataset_info, segment, democorpus (dataset folders);
presets, model, targets, losses, train, checkpoint, runtime (the network and its training); infer (a
checkpoint + speech -> motion); metrics, evaluate (objective evaluation); donors, loudness, stimuli, manifest
(the study's stimulus folder); errors, files, progress (shared helpers).
"""

__version__ = "0.1.0"
