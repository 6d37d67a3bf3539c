"""``cone-manipulator demo``: what it refuses before it starts anything (the run itself is ``make demo``)."""

from cone_manipulator.demo import cli_main


def test_an_output_folder_that_cannot_be_made_is_refused_before_the_nodes_start(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert cli_main(["--out", str(blocker / "demo")]) == 2          # was a NotADirectoryError traceback
    output = capsys.readouterr()
    assert f"cone-manipulator demo: cannot write to {blocker / 'demo'}" in output.err
    assert "ROS_DOMAIN_ID" not in output.out                          # nothing started, not even its set-up
