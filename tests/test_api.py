import hybgrax
import hybgrax.quality


def test_public_api_is_exported():
    for name in hybgrax.__all__:
        assert hasattr(hybgrax, name), name
    assert callable(hybgrax.quality.object_mask_from_depth)
    assert set(hybgrax.PAPER_GRIPPERS) <= set(hybgrax.PRESETS)
