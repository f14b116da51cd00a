# partminer curated tag dictionary: chair
# The paper's manual tag dictionary (Sec. 6, "Input Data"): the relevant English nouns of the
# category and their synonyms. Foreign words and misspellings are mostly NOT listed (that is
# what makes tags sparse). Format: partminer.tags.TagDictionary.from_yaml.

category: chair
match_plurals: true
tags:
  seat:                   # Init 2.4% of shapes (Table tab:labelfrequency)
    synonyms: [seat, seatcushion]
    patterns: []
  back:                   # Init 0.9% of shapes (Table tab:labelfrequency)
    synonyms: [back, backrest, chairback]
    patterns: []
  arm:                    # Init 1.5% of shapes (Table tab:labelfrequency)
    synonyms: [arm, armrest]
    patterns: []
  leg:                    # Init 3.6% of shapes (Table tab:labelfrequency)
    synonyms: [leg, chairleg]
    patterns: []
  wheel:                  # Init 1.4% of shapes (Table tab:labelfrequency)
    synonyms: [wheel, caster, castor]
    patterns: []
exclude: [legrest, backplate]
