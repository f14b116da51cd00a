# partminer curated tag dictionary: bus
# The paper's manual tag dictionary (Sec. 6, "Input Data"): the relevant English nouns of the
# category and their synonyms. Foreign words and misspellings are mostly NOT listed (that is
# what makes tags sparse). Format: partminer.tags.TagDictionary.from_yaml.

category: bus
match_plurals: true
tags:
  seat:                   # Init 4.8% of shapes (Table tab:labelfrequency)
    synonyms: [seat, passengerseat, bench]
    patterns: []
  wheel:                  # Init 8.3% of shapes (Table tab:labelfrequency)
    synonyms: [wheel, tire, tyre, rueda]
    patterns: []
  mirror:                 # Init 1.7% of shapes (Table tab:labelfrequency)
    synonyms: [mirror, sidemirror, rearview]
    patterns: []
exclude: [busstop]
