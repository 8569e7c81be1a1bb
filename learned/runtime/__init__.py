"""Prediction at run time: the fast inference path (`inference`, with its compiled kernels), the batch
`predictor.Predictor` and the tracker-facing `online.OnlinePredictor`.

Imports `learned.model` and the layers below it.
"""
