"""armreflex.training: envs, rewards, prioritised replay, learners, LSTM training, quantisation.

Importing the package registers the gymnasium envs (:mod:`armreflex.training.registration`).
"""

from armreflex.training.registration import register_envs

register_envs()
