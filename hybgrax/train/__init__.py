"""Training: shared machinery (``common``), ``grconvnet``, ``gadanext``, toy data for tests (``toy_data``).

Entry points: ``hybgrax.train.grconvnet.train_grconvnet`` and
``hybgrax.train.gadanext.train_gadanext`` (CLI: ``hybgrax train grconvnet|gadanext``).
"""
