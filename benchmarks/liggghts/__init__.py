"""LIGGGHTS-PUBLIC peer decks of vigs scenes (deck.py)."""
