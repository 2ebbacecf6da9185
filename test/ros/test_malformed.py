"""Malformed inputs that bench/bench_fuzz.py found a node mishandling, each alone: the node
rejects or reports it and answers the next valid input as before."""

from __future__ import annotations

from conftest import spin_until
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import ListParameters, SetParameters, SetParametersAtomically

NODE = "/loadshare/qp_postplanner"


def _call(ros_node, client, request):
    assert client.wait_for_service(timeout_sec=30)
    future = client.call_async(request)
    assert spin_until(ros_node, future.done, 10.0), "no answer"
    return future.result()


def _double(name: str, value: float) -> ParameterMsg:
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                        double_value=value))


def test_a_parameter_of_an_unknown_type_is_rejected_and_the_node_stays_up(ros_node, start_node):
    """rclpy's parameter service raised on a value type ParameterType does not define, which
    ended the node."""
    proc = start_node("qp_postplanner")
    client = ros_node.create_client(SetParameters, f"{NODE}/set_parameters")
    atomic = ros_node.create_client(SetParametersAtomically, f"{NODE}/set_parameters_atomically")
    unknown = ParameterMsg(name="epsilon", value=ParameterValue(type=64))
    good = _double("mass", 2.0)

    results = _call(ros_node, client, SetParameters.Request(parameters=[unknown, good])).results
    assert [r.successful for r in results] == [False, True]
    assert "epsilon" in results[0].reason and "64" in results[0].reason
    result = _call(ros_node, atomic, SetParametersAtomically.Request(parameters=[good, unknown])).result
    assert not result.successful and "epsilon" in result.reason
    assert proc.proc.poll() is None, "the node died"
    again = _call(ros_node, client, SetParameters.Request(parameters=[_double("mass", 3.0)]))
    assert again.results[0].successful
    assert proc.stop() == 0


def test_a_parameter_without_a_name_is_rejected(ros_node, start_node):
    """rclpy lets an empty name past its check for undeclared parameters (``any()`` of the names)
    and declared it."""
    start_node("qp_postplanner")
    client = ros_node.create_client(SetParameters, f"{NODE}/set_parameters")
    result = _call(ros_node, client, SetParameters.Request(parameters=[_double("", 1.0)])).results[0]
    assert not result.successful and "name" in result.reason
    lister = ros_node.create_client(ListParameters, f"{NODE}/list_parameters")
    assert "" not in _call(ros_node, lister, ListParameters.Request()).result.names
