"""Tests of partminer.tags: tokenising, matching rules, suggestion counts, YAML round trip.

The raw names below are copied verbatim from the real CC0 files in ../shared/data/real (Quaternius
car/train FBX files, Kenney car kit GLBs, Kenney furniture FBX files).
"""

from __future__ import annotations

import pytest
import yaml

from partminer.errors import ConfigError
from partminer.tags import TagDictionary, normalize_name, singular, tokenize

# node names per file, as the importer reports them (root node names included)
REAL_NAMES = {
    "BasicCar.fbx": ["RootNode", "Sun.001", "Sun", "BackWheels", "FrontWheels", "Car", "Lamp", "Camera"],
    "CopCar.fbx": ["RootNode", "BackWheels", "Sun.001", "Sun", "FrontWheels", "Lamp", "Camera", "CopCar"],
    "RaceCar.fbx": ["RootNode", "FrontWheels.001", "Sun.001", "Sun", "Cube", "Lamp", "Camera", "FrontWheels"],
    "SimpleCarHigh.fbx": ["RootNode", "FrontWheels.000", "FrontWheels.001", "Lamp", "Camera", "Cube.001"],
    "SportsCar.fbx": ["RootNode", "SportsCar", "SportsCar_BackWheels", "SportsCar_FrontLeftWheel",
                      "SportsCar_FrontRightWheel"],
    "NormalCar2.fbx": ["RootNode", "NormalCar2", "NormalCar2_BackWheels", "NormalCar2_FrontLeftWheel",
                       "NormalCar2_FrontRightWheel"],
    "ambulance.glb": ["ROOT", "body", "wheel-front-right", "wheel-front-left", "wheel-back-right",
                      "wheel-back-left", "door-right", "door-left"],
    "CargoTrain_Wagon.fbx": ["RootNode", "CargoTrain_Wagon", "Wheels1", "Wheels2", "Wheels3", "Wheels4"],
    "bedBunk.fbx": ["RootNode", "bedBunk", "coverBottom", "coverTop", "pillowBottom", "pillowTop"],
    "bedSingle.fbx": ["RootNode", "bedSingle", "cover 1", "pillow 1"],
}

WHEEL = TagDictionary({"wheel": ["wheel", "wheels"]}, category="car")


# ---------------------------------------------------------------------------- tokenize
@pytest.mark.parametrize(
    "name, tokens, qualifiers",
    [
        ("SportsCar_FrontLeftWheel", ["sports", "car", "wheel"], ["front", "left"]),
        ("Cop _SUV_BackWheels", ["cop", "suv", "wheels"], ["back"]),
        ("wheel-front-left", ["wheel"], ["front", "left"]),
        ("Front Wheels", ["wheels"], ["front"]),
        ("Sun.001", ["sun"], []),
        ("Cube", ["cube"], []),
        ("Mesh.012", ["mesh"], []),
        ("Group#3", ["group"], []),
        ("Box01", ["box"], []),
        ("door_0", ["door"], []),
        ("polySurface12", ["poly", "surface"], []),
        ("wheelFL", ["wheel"], ["fl"]),
        ("Wheel_RR", ["wheel"], ["rr"]),
        ("HTMLParser", ["html", "parser"], []),
        ("BackPillow", ["pillow"], ["back"]),
        ("Räder_vorne", ["rader"], ["vorne"]),
        ("cover 1", ["cover"], []),
        ("L_mirror", ["mirror"], ["l"]),
        ("", [], []),
        (None, [], []),
    ],
)
def test_tokenize(name, tokens, qualifiers):
    assert tokenize(name) == (tokens, qualifiers)


def test_normalize_name():
    assert normalize_name("SportsCar_FrontLeftWheel") == "sports car front left wheel"
    assert normalize_name("Cop _SUV_BackWheels") == "cop suv back wheels"
    assert normalize_name("Sun.001") == "sun"
    assert normalize_name("  ") == ""
    assert normalize_name(None) == ""


def test_singular():
    assert [singular(w) for w in ["wheels", "bodies", "glasses", "boxes", "benches", "wheel",
                                  "bus", "chassis", "glass", "legs", "tires", "arm"]] == [
        "wheel", "body", "glass", "box", "bench", "wheel", "bus", "chassis", "glass", "leg",
        "tire", "arm"]


# ---------------------------------------------------------------------------- tag_of
@pytest.mark.parametrize(
    "name, tag",
    [
        ("SportsCar_FrontLeftWheel", "wheel"),
        ("Cop _SUV_BackWheels", "wheel"),
        ("wheel-front-left", "wheel"),
        ("Front Wheels", "wheel"),
        ("FrontWheels.001", "wheel"),
        ("Wheels3", "wheel"),
        ("WHEEL", "wheel"),
        ("Sun.001", None),
        ("Cube", None),
        ("Cube.001", None),
        ("Camera", None),
        ("RootNode", None),
        ("", None),
        (None, None),
    ],
)
def test_tag_of_real_names(name, tag):
    assert WHEEL.tag_of(name) == tag


def test_plural_handling_is_explicit():
    only_singular = TagDictionary({"wheel": ["wheel"]})
    assert only_singular.tag_of("BackWheels") == "wheel"  # via singular()
    assert only_singular.tag_of("Wheel") == "wheel"
    strict = TagDictionary({"wheel": ["wheel"]}, match_plurals=False)
    assert strict.tag_of("BackWheels") is None
    assert strict.tag_of("wheel_2") == "wheel"
    both = TagDictionary({"wheel": ["wheel", "wheels"]}, match_plurals=False)
    assert both.tag_of("BackWheels") == "wheel"
    # singular applies to synonyms too: a plural synonym catches the singular form
    plural_syn = TagDictionary({"leg": ["legs"]})
    assert plural_syn.tag_of("leg_front") == "leg"


def test_head_noun_wins_and_longer_span():
    d = TagDictionary({"wheel": ["wheel"], "cover": [], "pillow": [], "backpillow": [],
                       "leg": [], "back": ["backrest"]})
    assert d.tag_of("WheelCover") == "cover"      # last matching word wins
    assert d.tag_of("CoverWheel") == "wheel"
    assert d.tag_of("BackPillow") == "backpillow"  # longer span at the same end
    assert d.tag_of("back_pillow_2") == "backpillow"
    assert d.tag_of("pillowTop") == "pillow"       # a trailing qualifier is not a head
    assert d.tag_of("LegBackLeft") == "leg"        # qualifier-only match loses to content
    assert d.tag_of("Back") == "back"              # ... but counts when nothing else matched
    assert d.tag_of("Backrest.002") == "back"
    assert d.tag_of("left") is None


def test_exclude_removes_words():
    d = TagDictionary({"wheel": ["wheel", "wheels"]}, exclude=["steering wheel", "sun"])
    assert d.exclude == ["steeringwheel", "sun"]
    assert d.tag_of("SteeringWheel") is None
    assert d.tag_of("steering_wheel.001") is None
    assert d.tag_of("SteeringWheels") is None
    assert d.tag_of("Wheel_steer") == "wheel"
    assert d.tag_of("WheelSun") == "wheel"


def test_patterns():
    d = TagDictionary({"wheel": {"synonyms": ["wheel"], "patterns": ["whe+l", "rad(er)?"]}})
    assert d.tag_of("wheeeel_FL") == "wheel"
    assert d.tag_of("Räder") == "wheel"  # accents removed before matching
    assert d.tag_of("Rad") == "wheel"
    assert d.tag_of("radiator") is None  # patterns match whole words (fullmatch)


def test_conflicting_synonym_is_an_error():
    with pytest.raises(ConfigError, match="'tire' is listed under both 'wheel' and 'tire'"):
        TagDictionary({"wheel": ["wheel", "tire"], "tire": ["tyre"]})
    with pytest.raises(ConfigError, match="bad pattern"):
        TagDictionary({"wheel": {"patterns": ["(("]}})
    with pytest.raises(ConfigError, match="unknown keys"):
        TagDictionary({"wheel": {"synonym": ["x"]}})


# ---------------------------------------------------------------------------- suggest / counts
def test_suggest_counts_real_names():
    d = TagDictionary.suggest(REAL_NAMES, category="car", min_shapes=2)
    n = len(REAL_NAMES)
    assert d.n_shapes == n == 10
    # wheel: all 8 vehicles; plural forms grouped under the singular
    assert d.counts["wheel"] == 8
    assert d.tags["wheel"] == ["wheel", "wheels"]
    assert d.counts["car"] == 4   # BasicCar 'Car', CopCar, SportsCar, NormalCar2
    assert d.counts["cover"] == 2 and d.counts["pillow"] == 2 and d.counts["bed"] == 2
    # generic names, non-part nodes, qualifiers and numbers never suggested
    for bad in ["sun", "lamp", "camera", "cube", "root", "rootnode", "front", "back", "left"]:
        assert bad not in d.tags, bad
    # most frequent first
    assert next(iter(d.tags)) == "wheel"
    # the dictionary it suggests maps the real names back
    assert d.tag_of("SportsCar_FrontLeftWheel") == "wheel"
    assert d.tag_of("Sun.001") is None


def test_suggest_exact_table():
    names = {
        "a": ["root", "Wheel_FL", "wheel_FR", "door_right", "Mesh"],
        "b": ["Group", "FrontWheels", "BackWheels", "Camera", "door_left"],
        "c": ["Cube", "seat"],
        "d": ["BackPillow", "BackPillow.001"],
        "e": ["back_pillow", "pillow"],
    }
    d = TagDictionary.suggest(names, min_shapes=1)
    assert d.counts == {"wheel": 2, "door": 2, "pillow": 2, "backpillow": 2, "seat": 1}
    assert list(d.tags) == ["backpillow", "door", "pillow", "wheel", "seat"]
    assert d.tags["wheel"] == ["wheel", "wheels"]
    assert d.frequency(names) == {"backpillow": 40.0, "door": 40.0, "pillow": 20.0,
                                  "wheel": 40.0, "seat": 20.0}
    d2 = TagDictionary.suggest(names, min_shapes=2)
    assert "seat" not in d2.tags
    d3 = TagDictionary.suggest(names, min_shapes=1, min_fraction=0.3, max_tags=2)
    assert list(d3.tags) == ["backpillow", "door"]


def test_compound_needs_support():
    # a compound of two words needs half the shapes of its rarer word
    names = [["SportsCar_wheel"], ["SportsCar"], ["wheel"], ["car"], ["car"]]
    d = TagDictionary.suggest(names, min_shapes=1)
    assert d.counts == {"car": 4, "sport": 2, "sportscar": 2, "wheel": 2, "carwheel": 1}
    assert d.tags["sport"] == ["sport", "sports"]
    d = TagDictionary.suggest(names, min_shapes=1, compound_ratio=0.6)
    assert "carwheel" not in d.counts
    # a qualifier compound is suggested only when its mirror is rare
    names = [["BackPillow"], ["back_pillow"], ["pillow"], ["FrontWheel", "BackWheel"],
             ["front_wheel", "rear_wheel"], ["pillowTop", "pillowBottom"], ["wheel_side"]]
    d = TagDictionary.suggest(names, min_shapes=1)
    assert d.counts == {"pillow": 4, "wheel": 3, "backpillow": 2}
    names = [["gas_tank"], ["tank"], ["tank"], ["tank"], ["tank_gas"]]
    d = TagDictionary.suggest(names, min_shapes=1)
    # 'gastank' in 1 shape, 'gas' in 2: 1 >= 0.5 * 2, kept; 'tankgas' likewise
    assert d.counts["tank"] == 5 and d.counts["gas"] == 2 and d.counts["gastank"] == 1


# ---------------------------------------------------------------------------- YAML
def test_yaml_round_trip_and_comments(tmp_path):
    d = TagDictionary.suggest(REAL_NAMES, category="car", min_shapes=2)
    text = d.to_yaml()
    assert "  wheel:" in text and "# 80.0% of shapes (8 of 10)" in text
    parsed = yaml.safe_load(text)
    assert parsed["category"] == "car"
    assert parsed["tags"]["wheel"] == {"synonyms": ["wheel", "wheels"], "patterns": []}
    back = TagDictionary.from_yaml(text)
    assert back == d
    p = d.save(tmp_path / "tags.yaml")
    assert TagDictionary.from_yaml(p) == d
    assert TagDictionary.from_yaml(str(p)) == d


def test_yaml_contract_format():
    text = """
category: car
tags:
  wheel:                      # 17.4% of shapes
    synonyms: [wheel, wheels, tire]
    patterns: []
  mirror: [mirror, "side mirror"]
exclude: [steeringwheel]
"""
    d = TagDictionary.from_yaml(text)
    assert d.category == "car" and d.match_plurals is True
    assert d.tags == {"wheel": ["wheel", "wheels", "tire"], "mirror": ["mirror", "sidemirror"]}
    assert d.tag_of("Tire_FL") == "wheel"
    assert d.tag_of("SideMirror_L") == "mirror"
    assert d.tag_of("SteeringWheel") is None


def test_yaml_quotes_special_words():
    d = TagDictionary({"no": ["no"], "on": []}, category="yes")
    back = TagDictionary.from_yaml(d.to_yaml())
    assert back == d and back.category == "yes"


def test_yaml_errors(tmp_path):
    with pytest.raises(ConfigError, match="not valid YAML"):
        TagDictionary.from_yaml("tags: [a\n")
    with pytest.raises(ConfigError, match="unknown keys"):
        TagDictionary.from_yaml("tagz: {}\n")
    with pytest.raises(ConfigError, match="missing.yaml: tag dictionary file not found"):
        TagDictionary.from_yaml(tmp_path / "missing.yaml")


# ---------------------------------------------------------------------------- real files
@pytest.mark.realdata
def test_real_files_through_the_reader(real_data):
    """Names as partminer.io.read gives them (cameras and lights dropped, invented roots None)."""
    import partminer.io as pio

    q = real_data / "quaternius" / "FreeModels by Quaternius[Patreon]" / "Vehicles"
    k = real_data / "kenney-car-kit" / "Models"
    files = [q / "Basic Car Pack - Jan 2017" / "FBX" / f"{n}.fbx" for n in ("BasicCar", "CopCar", "RaceCar")]
    files += [q / "Realistic Car Pack - Nov 2018" / "FBX" / f"{n}.fbx"
              for n in ("SportsCar", "SUV", "Cop_SUV")]
    files += [k / "GLB format" / "sedan-sports.glb", k / "OBJ format" / "sedan-sports.obj",
              k / "FBX format" / "sedan-sports.fbx"]
    names = {f.parent.parent.name + "/" + f.name: list(pio.read(f).graph.name) for f in files}
    assert names["Realistic Car Pack - Nov 2018/Cop_SUV.fbx"][1] == "Cop _SUV_BackWheels"
    assert names["Basic Car Pack - Jan 2017/RaceCar.fbx"] == [None, "FrontWheels.001", "Cube", "FrontWheels"]
    d = TagDictionary.suggest(names, category="car", min_shapes=2)
    assert d.n_shapes == 9
    assert d.counts == {"wheel": 9, "body": 3, "car": 3, "spoiler": 3, "cop": 2, "sport": 2, "suv": 2}
    assert d.tags["wheel"] == ["wheel", "wheels"] and d.tags["sport"] == ["sport", "sports"]
    car = TagDictionary.from_yaml(
        "category: car\ntags:\n  wheel: [wheel, wheels]\n  body: [body]\n  spoiler: []\n")
    tagged = {key: [car.tag_of(n) for n in ns] for key, ns in names.items()}
    assert tagged["Basic Car Pack - Jan 2017/RaceCar.fbx"] == [None, "wheel", None, "wheel"]
    assert tagged["Realistic Car Pack - Nov 2018/Cop_SUV.fbx"] == [None, "wheel", None, "wheel", "wheel"]
    assert tagged["Models/sedan-sports.fbx"] == [None, "wheel", "body", "spoiler", "wheel", "wheel", "wheel"]
    assert car.frequency(names) == {"wheel": 100.0, "body": pytest.approx(100 / 3),
                                    "spoiler": pytest.approx(100 / 3)}
