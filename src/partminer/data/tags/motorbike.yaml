# partminer curated tag dictionary: motorbike
# The paper's manual tag dictionary (Sec. 6, "Input Data"): the relevant English nouns of the
# category and their synonyms. Foreign words and misspellings are mostly NOT listed (that is
# what makes tags sparse). Format: partminer.tags.TagDictionary.from_yaml.

category: motorbike
match_plurals: true
tags:
  seat:                   # Init 23.5% of shapes (Table tab:labelfrequency)
    synonyms: [seat, saddle]
    patterns: []
  engine:                 # Init 21.7% of shapes (Table tab:labelfrequency)
    synonyms: [engine, motor]
    patterns: []
  gastank:                # Init 14.6% of shapes (Table tab:labelfrequency)
    synonyms: [gastank, fueltank, tank]
    patterns: []
  exhaust:                # Init 1.8% of shapes (Table tab:labelfrequency)
    synonyms: [exhaust, exhaustpipe, muffler]
    patterns: []
  handle:                 # Init 8.9% of shapes (Table tab:labelfrequency)
    synonyms: [handle, handlebar, handlebars]
    patterns: []
  wheel:                  # Init 41.6% of shapes (Table tab:labelfrequency)
    synonyms: [wheel, tire, tyre]
    patterns: []
exclude: [bikestand]
