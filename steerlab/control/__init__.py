"""High-level control: who steers the policy, and how (in-context prompts and the VLM client so far)."""

from steerlab.control.prompts import (
    HISTORY_LIMIT,
    MODES,
    PROMPT_NAMES,
    HistoryItem,
    VLMAnswerError,
    build_pointing_prompt,
    build_prompt,
    fill_placeholders,
    find_placeholders,
    load_prompt,
    parse_final_command,
    parse_point,
)
from steerlab.control.vlm import AskResult, VLMClient, VLMError, VLMResponseError, VLMStats, VLMTransportError
