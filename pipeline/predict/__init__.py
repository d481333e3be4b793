"""+1 s path prediction: dataset builder, cv / kalman baselines, LSTM, training, checkpoints."""
