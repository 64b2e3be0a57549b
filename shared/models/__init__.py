"""The PLBM models: encoders (RBM + temporal convolution), the LSTM decoder, their checkpoints."""
