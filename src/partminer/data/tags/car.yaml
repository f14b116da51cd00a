# partminer curated tag dictionary: car
# The paper's manual tag dictionary (Sec. 6, "Input Data"): the relevant English nouns of the
# category and their synonyms. Foreign words and misspellings are mostly NOT listed (that is
# what makes tags sparse). Format: partminer.tags.TagDictionary.from_yaml.

category: car
match_plurals: true
tags:
  wheel:                  # Init 17.4% of shapes (Table tab:labelfrequency)
    synonyms: [wheel, wheelassembly, rueda]
    patterns: []
  tire:                   # Init 5.3% of shapes (Table tab:labelfrequency)
    synonyms: [tire, tyre, tires, tyres]
    patterns: []
  rim:                    # Init 4.1% of shapes (Table tab:labelfrequency)
    synonyms: [rim, wheelrim, felge]
    patterns: []
  door:                   # Init 19.9% of shapes (Table tab:labelfrequency)
    synonyms: [door, doorpanel]
    patterns: []
  window:                 # Init 9.5% of shapes (Table tab:labelfrequency)
    synonyms: [window, windshield, windscreen, glass, windowglass]
    patterns: []
  hood:                   # Init 12.2% of shapes (Table tab:labelfrequency)
    synonyms: [hood, bonnet]
    patterns: []
  trunk:                  # Init 4.5% of shapes (Table tab:labelfrequency)
    synonyms: [trunk, boot, trunklid]
    patterns: []
  roof:                   # Init 2.4% of shapes (Table tab:labelfrequency)
    synonyms: [roof, rooftop]
    patterns: []
  bumper:                 # Init 15.2% of shapes (Table tab:labelfrequency)
    synonyms: [bumper]
    patterns: []
  headlight:              # Init 14.6% of shapes (Table tab:labelfrequency)
    synonyms: [headlight, headlamp, frontlight]
    patterns: []
  mirror:                 # Init 6.9% of shapes (Table tab:labelfrequency)
    synonyms: [mirror, sidemirror, wingmirror, rearview]
    patterns: []
  spoiler:                # Init 2.8% of shapes (Table tab:labelfrequency)
    synonyms: [spoiler, rearwing]
    patterns: []
  exhaust:                # Init 7.2% of shapes (Table tab:labelfrequency)
    synonyms: [exhaust, exhaustpipe, muffler, tailpipe]
    patterns: []
  fender:                 # Init 1.1% of shapes (Table tab:labelfrequency)
    synonyms: [fender, mudguard, wheelarch]
    patterns: []
  floor:                  # Init 2.6% of shapes (Table tab:labelfrequency)
    synonyms: [floor, underbody, floorpan]
    patterns: []
exclude: [steeringwheel, wheelhouse, sparewheel]
