"""The participant-facing texts of the study app in Japanese and English, and each request's language.

Study-specific texts (questions, scale labels, buttons, title, and the welcome, consent, instructions and end
texts of study/texts.py) come from the definition; these are the pages' own.
"""

from __future__ import annotations

from flask import g, request

MESSAGES: dict[str, dict[str, str]] = {
    "en": {
        "welcome_heading": "Welcome",
        "welcome_needs": "You need headphones or speakers and a window of at least {width} x {height} "
        "pixels.",
        "consent_heading": "Consent",
        "consent_researcher": "Who runs the study",
        "consent_contact": "Contact",
        "consent_purpose": "Purpose",
        "consent_stored": "What is stored",
        "consent_retention": "How long it is kept",
        "consent_checkbox": "I have read the above and agree to take part.",
        "consent_submit": "Start the study",
        "consent_required": "Please tick the box to agree before starting.",
        "screen_too_small": "Your window is {width} x {height} pixels; this study needs at least {min_width} "
        "x {min_height}. Please enlarge the window or use a larger screen, then try again.",
        "screen_unknown": "Your browser did not report its window size. Please enable JavaScript and try "
        "again.",
        "noscript": "This study needs JavaScript. Please enable it and reload the page.",
        "instructions_heading": "Instructions",
        "sound_heading": "Sound check",
        "sound_body": "Press the button to hear a number of {n_digits} digits, spoken one digit at a time, "
        "then type the digits you heard. You have {max_attempts} attempt(s).",
        "sound_play": "Play the number",
        "sound_number": "Which number did you hear?",
        "sound_submit": "Continue",
        "sound_wrong": "That was not the number played. A new number has been drawn: please check your sound "
        "and listen again ({left} attempt(s) left).",
        "sound_digits_required": "Please type the {n_digits} digits you heard.",
        "attention_heading": "A short check",
        "attention_submit": "Continue",
        "attention_required": "Please choose an answer.",
        "trial_heading": "Page {n} of {total}",
        "position_left": "Left",
        "position_centre": "Centre",
        "position_right": "Right",
        "end_heading": "Thank you",
        "end_code": "Your code for the recruitment site:",
        "end_redirect": "Return to the recruitment site",
        "end_redirecting": "You are being returned to the recruitment site.",
        "already_done": "This participant id has already taken part in this study.",
        "expired": "The time reserved for your session has run out, so your answers can no longer be added. "
        "Thank you for your time.",
        "no_session": "Your session was not found. Please open the study link again.",
        "no_study": "No study is running at the moment.",
        "out_of_order": "This page is not the next one of your session. Please continue from the current "
        "page.",
        "answer_changed": "This page was already answered, with a different answer. Please reload the page "
        "to continue from where you are.",
        "listen_first": "The server has not seen this recording played to the end yet. Please play it to the "
        "end, then send your answers again.",
        "bad_request": "The request could not be understood.",
        "csrf": "Your session has expired or the page is out of date. Please reload the page.",
        "not_found": "This page does not exist.",
        "method_not_allowed": "This action is not possible here.",
        "too_large": "The request is too large.",
        "server_error": "Something went wrong on our side. Your saved answers are safe; please reload the "
        "page.",
        "storage_unavailable": "Your answers cannot be saved at this moment. They stay on the page and are "
        "sent again automatically; if this page does not recover, reload it in a minute.",
        "error_heading": "Sorry",
        "continue_link": "Continue the study",
        "reload_link": "Reload and continue",
        "playing": "Playing…",
        "play_again": "Play again",
        "listen_to_end": "Please listen to the end before answering.",
        "saving": "Saving…",
        "save_failed_retrying": "Saving failed; trying again. Your answers stay on the page.",
        "answer_all": "Please answer every question for every animation.",
        "audio_blocked": "Your browser blocked the sound. Please press play again.",
        "load_failed": "This trial could not be loaded; please reload the page.",
        "position_centre-left": "Centre left",
        "position_centre-right": "Centre right",
        "slot_label": "Animation {n}",
        "listen_each": "Play each animation to the end to unlock its slider.",
        "rate_all": "Please set every slider before continuing.",
        "choose_all": "Please choose an answer for every question.",
    },
    "ja": {
        "welcome_heading": "ようこそ",
        "welcome_needs": "ヘッドホンまたはスピーカーと、{width} x {height} "
        "ピクセル以上のウィンドウが必要です。",
        "consent_heading": "参加への同意",
        "consent_researcher": "実施者",
        "consent_contact": "連絡先",
        "consent_purpose": "目的",
        "consent_stored": "記録する情報",
        "consent_retention": "保管期間",
        "consent_checkbox": "上記を読み、参加に同意します。",
        "consent_submit": "調査を始める",
        "consent_required": "始める前に、同意のチェックボックスにチェックを入れてください。",
        "screen_too_small": "お使いのウィンドウは {width} x {height} ピクセルです。この調査には {min_width} "
        "x {min_height} ピクセル以上が必要です。ウィンドウを大きくするか、"
        "より大きな画面でもう一度お試しください。",
        "screen_unknown": "ブラウザからウィンドウの大きさが取得できませんでした。JavaScript "
        "を有効にしてもう一度お試しください。",
        "noscript": "この調査には JavaScript が必要です。有効にしてからページを再読み込みしてください。",
        "instructions_heading": "説明",
        "sound_heading": "音声の確認",
        "sound_body": "ボタンを押すと{n_digits}桁の数字が一桁ずつ読み上げられます。"
        "聞こえた数字を入力してください。回答できるのは{max_attempts}回までです。",
        "sound_play": "数字を再生",
        "sound_number": "聞こえた数字は何ですか？",
        "sound_submit": "次へ",
        "sound_wrong": "再生された数字と一致しません。新しい数字に変わりました。音が聞こえる状態か確認して、"
        "もう一度聞いてください（残り{left}回）。",
        "sound_digits_required": "聞こえた{n_digits}桁の数字を入力してください。",
        "attention_heading": "確認の質問",
        "attention_submit": "次へ",
        "attention_required": "回答を選んでください。",
        "trial_heading": "{total}ページ中{n}ページ目",
        "position_left": "左",
        "position_centre": "中央",
        "position_right": "右",
        "end_heading": "ご協力ありがとうございました",
        "end_code": "募集サイトに入力するコード：",
        "end_redirect": "募集サイトに戻る",
        "end_redirecting": "募集サイトに戻ります。",
        "already_done": "この参加者IDはすでにこの調査に参加しています。",
        "expired": "このセッションに確保された時間が過ぎたため、これ以上回答を追加できません。"
        "ご協力ありがとうございました。",
        "no_session": "セッションが見つかりません。調査のリンクをもう一度開いてください。",
        "no_study": "現在実施中の調査はありません。",
        "out_of_order": "このページはセッションの次のページではありません。現在のページから続けてください。",
        "answer_changed": "このページには別の回答がすでに保存されています。"
        "ページを再読み込みして、現在の位置から続けてください。",
        "listen_first": "この音声が最後まで再生されたことを、サーバーがまだ確認できていません。"
        "最後まで再生してから、もう一度回答を送信してください。",
        "bad_request": "リクエストを理解できませんでした。",
        "csrf": "セッションの有効期限が切れたか、ページが古くなっています。ページを再読み込みしてください。",
        "not_found": "このページは存在しません。",
        "method_not_allowed": "この操作はここではできません。",
        "too_large": "リクエストが大きすぎます。",
        "server_error": "サーバー側で問題が発生しました。保存済みの回答は失われていません。"
        "ページを再読み込みしてください。",
        "storage_unavailable": "現在、回答を保存できません。回答はページに残っており、"
        "自動的に再送信されます。回復しない場合は、1分ほど待ってからページを再読み込みしてください。",
        "error_heading": "申し訳ありません",
        "continue_link": "調査を続ける",
        "reload_link": "再読み込みして続ける",
        "playing": "再生中…",
        "play_again": "もう一度再生",
        "listen_to_end": "回答する前に最後まで聞いてください。",
        "saving": "保存中…",
        "save_failed_retrying": "保存に失敗しました。再試行しています。回答はページに残っています。",
        "answer_all": "すべてのアニメーションについて、すべての質問に答えてください。",
        "audio_blocked": "ブラウザが音声の再生をブロックしました。もう一度再生ボタンを押してください。",
        "load_failed": "この試行を読み込めませんでした。ページを再読み込みしてください。",
        "position_centre-left": "中央左",
        "position_centre-right": "中央右",
        "slot_label": "アニメーション{n}",
        "listen_each": "各アニメーションを最後まで再生すると、そのスライダーを動かせるようになります。",
        "rate_all": "次へ進む前に、すべてのスライダーを設定してください。",
        "choose_all": "すべての質問について回答を選んでください。",
    },
}
TRIAL_TEXT_KEYS = (
    "playing",
    "play_again",
    "listen_to_end",
    "saving",
    "save_failed_retrying",
    "answer_all",
    "audio_blocked",
    "load_failed",
)
# the texts each protocol's page adds to those (the page config's `text`, docs/study.md)
PROTOCOL_TEXT_KEYS = {
    "side-by-side": (),
    "sliders": ("listen_each", "rate_all"),
    "pairwise": ("choose_all",),
}
assert MESSAGES["en"].keys() == MESSAGES["ja"].keys(), "every text needs both languages"


def choose_language(languages: tuple[str, ...], setting: str, default: str) -> str:
    """The definition's fixed language, or the browser's best match among `languages` when it says 'auto'."""
    if setting != "auto":
        return setting
    return request.accept_languages.best_match(languages) or default


def t(key: str, **values: object) -> str:
    """The text `key` in the request's language: g.lang once chosen, else the browser's, else English."""
    lang = getattr(g, "lang", None)
    if lang is None:
        # e.g. an error before the study or the participant could be read from the database
        lang = (request.accept_languages.best_match(tuple(MESSAGES)) if request else None) or "en"
    text = MESSAGES[lang][key]
    return text.format(**values) if values else text
