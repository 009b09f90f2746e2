//! Transcripts (GENEA / Google-ASR JSON), GloVe vocabularies and word↔frame alignment as FineMotion does it.
