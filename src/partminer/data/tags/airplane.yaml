# partminer curated tag dictionary: airplane
# The paper's manual tag dictionary (Sec. 6, "Input Data"): the relevant English nouns of the
# category and their synonyms. Foreign words and misspellings are mostly NOT listed (that is
# what makes tags sparse). Format: partminer.tags.TagDictionary.from_yaml.

category: airplane
match_plurals: true
tags:
  body:                   # Init 2.3% of shapes (Table tab:labelfrequency)
    synonyms: [body, fuselage, mainbody]
    patterns: []
  wing:                   # Init 5.9% of shapes (Table tab:labelfrequency)
    synonyms: [wing, mainwing]
    patterns: []
  tail:                   # Init 1.5% of shapes (Table tab:labelfrequency)
    synonyms: [tail, empennage, tailsection]
    patterns: []
  engine:                 # Init 5.5% of shapes (Table tab:labelfrequency)
    synonyms: [engine, turbine, jetengine, motor]
    patterns: []
  missile:                # Init 0.4% of shapes (Table tab:labelfrequency)
    synonyms: [missile, rocket]
    patterns: []
exclude: [tailwheel, wingtip]
