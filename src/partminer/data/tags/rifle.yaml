# partminer curated tag dictionary: rifle
# The paper's manual tag dictionary (Sec. 6, "Input Data"): the relevant English nouns of the
# category and their synonyms. Foreign words and misspellings are mostly NOT listed (that is
# what makes tags sparse). Format: partminer.tags.TagDictionary.from_yaml.

category: rifle
match_plurals: true
tags:
  barrel:                 # Init 1.2% of shapes (Table tab:labelfrequency)
    synonyms: [barrel, gunbarrel]
    patterns: []
  bipod:                  # Init 1.7% of shapes (Table tab:labelfrequency)
    synonyms: [bipod]
    patterns: []
  scope:                  # Init 3.2% of shapes (Table tab:labelfrequency)
    synonyms: [scope, telescope, riflescope]
    patterns: []
  stock:                  # Init 3.2% of shapes (Table tab:labelfrequency)
    synonyms: [stock, buttstock]
    patterns: []
exclude: [stockade]
