import numpy as np

from ovrecon.pipeline.label import plausible_sizes
from ovrecon.vocab import Vocabulary


def test_size_gate_keeps_class_sizes_and_drops_walls():
    vocab = Vocabulary.load(None)
    mean, std = vocab.size_priors()
    car = mean[vocab.index("car")]
    wlh = np.array([car, car[[1, 0, 2]], [0.3, 15.0, 3.0], [8.0, 30.0, 6.0], [0.2, 0.2, 0.2]])
    assert plausible_sizes(wlh, mean, std, 3.0).tolist() == [True, True, False, False, False]


def test_size_gate_bound_holds_per_dimension():
    mean, std = np.array([[1.0, 2.0, 1.0]]), np.array([[0.1, 0.1, 0.1]])
    wlh = np.array([[1.29, 2.0, 1.0], [1.31, 2.0, 1.0], [1.0, 2.0, 0.69]])
    assert plausible_sizes(wlh, mean, std, 3.0).tolist() == [True, False, False]


def test_size_gate_empty():
    assert plausible_sizes(np.zeros((0, 3)), np.ones((2, 3)), np.ones((2, 3)), 3.0).shape == (0,)
