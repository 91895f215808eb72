"""TorchRL DDPG learners for the multi-mode PHEV: configs, learners, trainer, logging, policy loading.

Importing this package is cheap; torch and TorchRL load with :mod:`phev_marl.train.learners`.
"""
