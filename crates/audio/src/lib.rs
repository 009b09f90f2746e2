//! Audio features identical to FineMotion: WAV decoding, MFCC (python_speech_features semantics), 20 fps alignment, context windows, streaming.
