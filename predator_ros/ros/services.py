"""The registrar's services. Every request gets an answer: bad input is success=false with a message,
never an exception (one would stop the executor that serves the node).

Cheap answers (unknown ids, bad clouds) come at once, under any load: the services answer on a DDS participant
(an rclpy context, with a node and an executor) of their own, so a request never waits behind the cloud flood that
the node's participant takes in (its datagrams, its wait set, its executor threads); they share a reentrant callback
group, and only the work itself (a registration, a relocalization, a save) takes turns: one runs, WAITING more
wait on their own executor threads, and beyond that a request is answered "busy" rather than queued. A burst of
requests waits in the middleware until taken (REQUEST_DEPTH of each service), so every one gets its answer.
register_clouds registers in a child process (registration_worker.py), so the node runs on meanwhile.

  ~/register_keyframes  predator_ros_interfaces/RegisterKeyframes  verify a loop between two stored
                        keyframes with the full acceptance checks; the result is also published on
                        ~/loop_closures and, when accepted, enters the pose graph
  ~/register_clouds     predator_ros_interfaces/RegisterClouds  register any two clouds (nothing stored)
  ~/save_keyframes      std_srvs/Trigger  write keyframes, poses and loop edges to `save_directory`;
                        a later run loads them with `load_directory`
  ~/relocalize          predator_ros_interfaces/Relocalize  find a cloud (or the newest scan) in the map with
                        no prior: T_map_base, the matched keyframe and the evidence, or "not found: ..."
"""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from pathlib import Path

import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from predator_ros.mapping.acceptance import mean_overlap
from predator_ros.messages.decode import ConversionError, pointcloud2_to_array, transform_to_matrix
from predator_ros.ros.conversions import matrix_to_transform
from predator_ros_interfaces.srv import RegisterClouds, RegisterKeyframes, Relocalize

# The executor takes one request of a service at a time, each on a free thread: a burst waits in the middleware
# meanwhile, whose default depth (10) overwrote all but the newest 10 (their callers waited for ever). So requests
# are kept up to a depth no burst of callers reaches; those that carry clouds (MBs each) a smaller one.
REQUEST_DEPTH = {"register_keyframes": 1000, "save_keyframes": 1000, "register_clouds": 200, "relocalize": 200}


def _requests(service: str) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=REQUEST_DEPTH[service], reliability=ReliabilityPolicy.RELIABLE
    )


def _initial_guess(request):
    return transform_to_matrix(request.initial_guess) if request.use_initial_guess else None


def _fail(response, message: str):
    response.success, response.message = False, message
    return response


class RegistrarServices:
    WAITING = 2  # registrations or saves waiting for the one in progress, at most
    THREADS = 1 + WAITING + 3  # the one running, those waiting, and cheap answers meanwhile
    STOP_TIMEOUT_S = 1.5  # a request in progress is abandoned after this

    def __init__(self, node):
        """Serves `node`'s services (under its names, remapped as its own) from a participant of their own."""
        self.node = node
        self._running = threading.Lock()
        self._admitted = threading.BoundedSemaphore(1 + self.WAITING)
        self._context = Context()
        rclpy.init(context=self._context, domain_id=node.context.get_domain_id())
        self._server = Node(  # global arguments (remaps, parameters) are the registrar's, applied to the names
            f"{node.get_name()}_services",
            namespace=node.get_namespace(),
            context=self._context,
            use_global_arguments=False,
            start_parameter_services=False,
            enable_rosout=False,
        )
        group = ReentrantCallbackGroup()
        for srv_type, name, callback in (
            (RegisterKeyframes, "register_keyframes", self.register_keyframes),
            (RegisterClouds, "register_clouds", self.register_clouds),
            (Trigger, "save_keyframes", self.save_keyframes),
            (Relocalize, "relocalize", self.relocalize),
        ):
            self._server.create_service(
                srv_type,
                node.resolve_service_name(f"~/{name}"),
                callback,
                qos_profile=_requests(name),
                callback_group=group,
            )
        self._executor = MultiThreadedExecutor(num_threads=self.THREADS, context=self._context)
        self._executor.add_node(self._server)
        self._closing = False
        self._spin = threading.Thread(target=self._serve, name="registrar-services", daemon=True)
        self._spin.start()

    def _serve(self) -> None:
        """Spin until close(). SIGINT shuts every rclpy context down, this one too, possibly while the executor
        waits: what that raises here is the normal end of the node, not a traceback for its log."""
        try:
            self._executor.spin()
        except (ExternalShutdownException, _rclpy.InvalidHandle, _rclpy.RCLError):
            if self._context.ok() and not self._closing:
                raise

    def close(self) -> None:
        self._closing = True
        self._executor.shutdown(timeout_sec=self.STOP_TIMEOUT_S)
        self._spin.join(timeout=self.STOP_TIMEOUT_S)
        self._server.destroy_node()
        rclpy.try_shutdown(context=self._context)

    def busy(self) -> bool:
        """Whether a registration, relocalization or save is in progress."""
        return self._running.locked()

    @contextmanager
    def _turn(self):
        """True once it is this request's turn for heavy work; False at once when too many are waiting."""
        if not self._admitted.acquire(blocking=False):
            yield False
            return
        try:
            with self._running:
                yield True
        finally:
            self._admitted.release()

    def _busy(self, response):
        return _fail(
            response,
            f"busy: {1 + self.WAITING} registration, relocalization or save requests are in "
            "progress or waiting; try again later",
        )

    def _unknown_pair(self, source_id: int, target_id: int) -> str:
        """Why the pair cannot be verified, found without waiting (verify_pair checks again under its lock)."""
        if source_id == target_id:
            return f"source and target are the same keyframe {source_id}"
        keyframes = self.node.pipeline.keyframes
        return keyframes.lookup(source_id).reason or keyframes.lookup(target_id).reason

    def register_keyframes(self, request, response):
        try:
            init_T_target_source, problem = (
                _initial_guess(request),
                self._unknown_pair(request.source_id, request.target_id),
            )
            if problem:
                return _fail(response, problem)
            with self._turn() as admitted:
                if not admitted:
                    return self._busy(response)
                outcome = self.node.pipeline.verify_pair(request.source_id, request.target_id, init_T_target_source)
        except ConversionError as error:
            return _fail(response, f"initial_guess: {error}")
        except Exception as error:  # noqa: BLE001 - a service must answer whatever went wrong
            return _fail(response, f"verification failed: {error!r}")
        response.success, response.message = outcome.success, outcome.message
        if outcome.event is not None:
            response.loop_closure = self.node.on_loop_event(outcome.event)
        for revoked in outcome.revoked:  # earlier loops the pose graph rejected after this one
            self.node.on_loop_event(revoked)
        return response

    def register_clouds(self, request, response):
        start = time.perf_counter()
        try:
            init_T_target_source = _initial_guess(request)
            clouds = []
            for name in ("source", "target"):
                try:
                    clouds.append(pointcloud2_to_array(getattr(request, name)))
                except ConversionError as error:
                    return _fail(response, f"{name}: {error}")
            with self._turn() as admitted:
                if not admitted:
                    return self._busy(response)
                result = self.node.registration_worker.register(*clouds, init_T_target_source=init_T_target_source)
        except Exception as error:  # noqa: BLE001 - e.g. too few points, a bad guess, a failing network
            return _fail(response, str(error) if isinstance(error, ValueError) else repr(error))
        response.success = True
        response.t_target_source = matrix_to_transform(result.T_target_source)
        response.source_overlap = mean_overlap(result.source_overlap)
        response.target_overlap = mean_overlap(result.target_overlap)
        response.inlier_count, response.inlier_ratio = int(result.num_inliers), float(result.inlier_ratio)
        response.elapsed_s = time.perf_counter() - start
        response.message = (
            f"{result.method}: {len(clouds[0])} source / {len(clouds[1])} target points, "
            f"fitness {result.fitness:.3f}, rmse {result.rmse:.3f} m, {result.num_inliers} inliers"
        )
        return response

    def save_keyframes(self, request, response):
        directory = Path(self.node.parameters.settings.save_directory).expanduser()
        try:
            with self._turn() as admitted:
                if not admitted:
                    return self._busy(response)
                self.node.pipeline.save(directory)
        except (OSError, ValueError) as error:
            return _fail(response, f"could not save to {directory}: {error}")
        keyframes = self.node.pipeline.keyframes
        response.success = True
        response.message = (
            f"saved {keyframes.next_id} keyframes ({len(keyframes.stored())} stored) and "
            f"{len(self.node.pipeline.loops)} loops to {directory}"
        )
        return response

    def relocalize(self, request, response):
        if request.use_latest_scan:
            points = self.node.inputs.latest_scan
            if points is None:
                return _fail(response, "use_latest_scan: no scan received yet")
        else:
            try:
                points = pointcloud2_to_array(request.cloud)
            except ConversionError as error:
                return _fail(response, f"cloud: {error}")
            if len(points) == 0:
                return _fail(response, "cloud: no finite point")
        try:
            with self._turn() as admitted:  # PREDATOR on up to top_k keyframes: seconds
                if not admitted:
                    return self._busy(response)
                found = self.node.relocalize(points)
        except Exception as error:  # noqa: BLE001 - a service must answer whatever went wrong
            return _fail(response, f"relocalization failed: {error!r}")
        response.success, response.message, response.candidates_tried = found.found, found.reason, len(found.tried)
        if found.found:
            evidence = found.evidence
            response.t_map_base, response.keyframe_id = matrix_to_transform(found.T_map_base), found.keyframe_id
            response.inlier_count, response.inlier_ratio = int(evidence["num_inliers"]), evidence["inlier_ratio"]
            response.overlap_agreement = evidence["overlap_agreement"]
            response.descriptor_distance = evidence["descriptor_distance"]
        return response
