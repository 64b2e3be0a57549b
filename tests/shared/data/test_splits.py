"""The train / validation / test rule shared by training, tuning and the experiments."""

from shared.data.splits import TEST_STYLES, select, split_of


def test_held_out_styles_and_foreign_recordings_are_test():
    assert split_of("dataset-2_wave-right-hand_exhausted_003") == "test"
    assert split_of("dataset-1_bow_old_001") == "test"
    assert split_of("wavehand") == "test" and split_of("singer_seated") == "test"
    assert {"old", "exhausted"} <= set(TEST_STYLES)


def test_the_rest_is_split_by_a_stable_hash():
    names = [f"dataset-2_wave-left-hand_{s}_{k:03d}" for s in ("normal", "active", "feminine") for k in range(1, 9)]
    val = select(names, "validation")
    train = select(names, "train")
    assert val and train and not set(val) & set(train) and len(val) + len(train) == len(names)
    assert select(names, "validation") == val  # stable
