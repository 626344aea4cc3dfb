"""Adapters to the interfaces of neighbouring tools (docs/interop.md).

* :mod:`mjnav.interop.pettingzoo`: a PettingZoo ``ParallelEnv`` (Gymnasium spaces) over one or
  a batch of world instances, for TorchRL, BenchMARL, RLlib and SB3 through SuperSuit.
* :mod:`mjnav.interop.jaxmarl`: a JaxMARL ``MultiAgentEnv`` (jittable, dict per agent) for
  JaxMARL's IPPO/MAPPO.
* :mod:`mjnav.interop.onnx`: ONNX export of the deterministic policy, for onnxruntime on a robot.

Each submodule imports its own optional packages; importing this package imports none of them.
"""
