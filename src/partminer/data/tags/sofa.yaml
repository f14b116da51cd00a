# partminer curated tag dictionary: sofa
# The paper's manual tag dictionary (Sec. 6, "Input Data"): the relevant English nouns of the
# category and their synonyms. Foreign words and misspellings are mostly NOT listed (that is
# what makes tags sparse). Format: partminer.tags.TagDictionary.from_yaml.

category: sofa
match_plurals: true
tags:
  backpillow:             # Init 4.7% of shapes (Table tab:labelfrequency)
    synonyms: [backpillow, backcushion]
    patterns: []
  seat:                   # Init 2.7% of shapes (Table tab:labelfrequency)
    synonyms: [seat, seatcushion]
    patterns: []
  feet:                   # Init 3.1% of shapes (Table tab:labelfrequency)
    synonyms: [feet, foot, leg]
    patterns: []
exclude: [pillowcase]
