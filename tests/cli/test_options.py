import click
import pytest
from click.testing import CliRunner

from ovrecon.cli.main import cli
from ovrecon.cli.options import class_names, class_names_or_none


@pytest.mark.parametrize("value, expected", [(None, None), ("car", ("car",)), (" car, stroller ", ("car", "stroller")),
                                             ("none", ("none",))])
def test_class_names_parses_a_comma_list_in_order(value, expected):
    assert class_names(None, None, value) == expected


def test_class_names_or_none_takes_the_keyword():
    assert class_names_or_none(None, None, "None") == ()
    assert class_names_or_none(None, None, "car,truck") == ("car", "truck")


@pytest.mark.parametrize("value, message", [("car,,truck", "empty class name in 'car,,truck'"),
                                            ("car,", "empty class name in 'car,'"),
                                            ("car, car", "duplicate class names in 'car, car'")])
def test_class_names_refuses_empty_and_duplicate_names(value, message):
    with pytest.raises(click.BadParameter, match=message):
        class_names(None, None, value)


def test_label_and_predict_refuse_a_duplicate_class(tmp_path):
    for args in (("label", "--out", tmp_path / "r", "--classes", "stroller,stroller"),
                 ("predict", tmp_path, "--classes", "car,car")):
        result = CliRunner().invoke(cli, list(map(str, args)))
        assert result.exit_code == 2 and "duplicate class names in" in result.output, result.output
