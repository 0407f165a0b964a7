"""The collocation NLP: bases, the transcription, the tail parametrisations, the guesses."""
