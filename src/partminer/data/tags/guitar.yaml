# partminer curated tag dictionary: guitar
# The paper's manual tag dictionary (Sec. 6, "Input Data"): the relevant English nouns of the
# category and their synonyms. Foreign words and misspellings are mostly NOT listed (that is
# what makes tags sparse). Format: partminer.tags.TagDictionary.from_yaml.

category: guitar
match_plurals: true
tags:
  neck:                   # Init 3.1% of shapes (Table tab:labelfrequency)
    synonyms: [neck, guitarneck, fretboard, fingerboard]
    patterns: []
  body:                   # Init 0.8% of shapes (Table tab:labelfrequency)
    synonyms: [body, guitarbody, soundbox]
    patterns: []
exclude: [bodyshell]
