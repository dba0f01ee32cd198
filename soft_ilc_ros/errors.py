# Copyright 2026 soft_ilc_ros maintainers
#
# Redistribution and use in source and binary forms, with or without
# modification, are permitted provided that the following conditions are met:
#
#    * Redistributions of source code must retain the above copyright
#      notice, this list of conditions and the following disclaimer.
#
#    * Redistributions in binary form must reproduce the above copyright
#      notice, this list of conditions and the following disclaimer in the
#      documentation and/or other materials provided with the distribution.
#
#    * Neither the name of the copyright holder nor the names of its
#      contributors may be used to endorse or promote products derived from
#      this software without specific prior written permission.
#
# THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS "AS IS"
# AND ANY EXPRESS OR IMPLIED WARRANTIES, INCLUDING, BUT NOT LIMITED TO, THE
# IMPLIED WARRANTIES OF MERCHANTABILITY AND FITNESS FOR A PARTICULAR PURPOSE
# ARE DISCLAIMED. IN NO EVENT SHALL THE COPYRIGHT HOLDER OR CONTRIBUTORS BE
# LIABLE FOR ANY DIRECT, INDIRECT, INCIDENTAL, SPECIAL, EXEMPLARY, OR
# CONSEQUENTIAL DAMAGES (INCLUDING, BUT NOT LIMITED TO, PROCUREMENT OF
# SUBSTITUTE GOODS OR SERVICES; LOSS OF USE, DATA, OR PROFITS; OR BUSINESS
# INTERRUPTION) HOWEVER CAUSED AND ON ANY THEORY OF LIABILITY, WHETHER IN
# CONTRACT, STRICT LIABILITY, OR TORT (INCLUDING NEGLIGENCE OR OTHERWISE)
# ARISING IN ANY WAY OUT OF THE USE OF THIS SOFTWARE, EVEN IF ADVISED OF THE
# POSSIBILITY OF SUCH DAMAGE.

"""One exception hierarchy for the whole package (the qbmove protocol roots its own under it)."""


class SoftIlcError(Exception):
    """Base class of every error raised on purpose by soft_ilc_ros."""


class ConfigError(SoftIlcError, ValueError):
    """
    A parameter or input file is missing, ill-typed or out of range.

    The message names the parameter, the allowed range and what was given.
    """


class InfeasibleTrajectoryError(ConfigError):
    """The actuator cannot realise the requested motion (e.g. (11) has no solution in range)."""


class StateError(SoftIlcError):
    """An operation was requested at a time when it cannot be carried out."""


class TaskMismatchError(StateError):
    """Stored learning belongs to a different task and must not be mixed with this one."""


class SimulationError(SoftIlcError):
    """The physics simulation became unstable (non-finite or diverging state), state lost."""


class CdrError(SoftIlcError, ValueError):
    """Serialized message bytes that are not the message they claim to be (what, where, got)."""
