//! candle models in PyTorch layout (FineMotion seq2seq family), weights I/O, chunked inference, training and losses.
