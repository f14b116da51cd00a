# partminer curated tag dictionary: table
# The paper's manual tag dictionary (Sec. 6, "Input Data"): the relevant English nouns of the
# category and their synonyms. Foreign words and misspellings are mostly NOT listed (that is
# what makes tags sparse). Format: partminer.tags.TagDictionary.from_yaml.

category: table
match_plurals: true
tags:
  top:                    # Init 1.9% of shapes (Table tab:labelfrequency)
    synonyms: [top, tabletop, desktop]
    patterns: []
  leg:                    # Init 6.4% of shapes (Table tab:labelfrequency)
    synonyms: [leg, tableleg]
    patterns: []
exclude: [tabletennis, topology]
