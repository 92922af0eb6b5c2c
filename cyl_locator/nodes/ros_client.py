"""A small in-process ROS client with bounded waits: call services, set remote parameters, collect topics.

Used by cyl-demo and the tests. It has its own context and executor and spins only while waiting.
"""

import time

import rclpy
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

DISCOVERY_SETTLE_S = 0.5  # after a new client first sees its service


class RosClient:
    """A node of its own context for calling services and collecting messages, spun only while waiting.

    ``domain_id``: the ROS domain (None: ``ROS_DOMAIN_ID``'s).
    """

    def __init__(self, name: str, domain_id: int | None = None) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {}
        self._clients: dict[tuple[type, str], object] = {}

    def subscribe(self, msg_type: type, topic: str, qos: object = 10) -> list:
        """Collect every message of ``topic`` into the returned list."""
        box = self.received.setdefault(topic, [])
        self.node.create_subscription(msg_type, topic, box.append, qos)
        return box

    def spin_until(self, condition: object, timeout: float, what: str) -> None:
        """Spin until ``condition()`` holds; TimeoutError naming ``what`` after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, srv_type: type, name: str, request: object, timeout: float = 30.0) -> object:
        """Call a service (waiting for it first); the response."""
        client = self._clients.get((srv_type, name))
        if client is None:
            client = self.node.create_client(srv_type, name)
            self.spin_until(client.service_is_ready, timeout, f"service {name}")
            # "ready" is this side's view; the server drops a response to a client it has not discovered yet
            # (Fast DDS waits 100 ms, then "failed to send response (timeout)"), so give discovery time
            settle = time.monotonic() + DISCOVERY_SETTLE_S
            self.spin_until(lambda: time.monotonic() > settle, DISCOVERY_SETTLE_S + 1.0, "discovery")
            self._clients[(srv_type, name)] = client
        self.spin_until(client.service_is_ready, timeout, f"service {name}")
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"the response of {name}")
        return future.result()

    def set_parameters(self, node_name: str, **values: object) -> list:
        """Set parameters of a remote node (dots in names as '__'); the SetParametersResult list."""
        request = SetParameters.Request(parameters=[
            Parameter(k.replace("__", "."), value=v).to_parameter_msg() for k, v in values.items()])
        return self.call(SetParameters, f"{node_name}/set_parameters", request).results

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
